"""A client of Foxglove's WebSocket protocol, for the live view's tests: it connects, reads
the server's `serverInfo` and `advertise`, subscribes to topics, and decodes each
`messageData` with the schema its channel advertised (Protobuf from the advertised
FileDescriptorSet, JSON checked against the advertised JSON Schema). Spec:
github.com/foxglove/ws-protocol, docs/spec.md.

It offers both names of the protocol's version 1: `foxglove.sdk.v1`, the one foxglove-sdk's
server accepts (every release of it; it answers `foxglove.websocket.v1` alone with HTTP
400), and `foxglove.websocket.v1`, the spec's original name for the same protocol
(Foxglove, github.com/orgs/foxglove/discussions/1131: the two are identical for now).
"""

from __future__ import annotations

import base64
import json
import struct
import time

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01                     # binary opcode: subscription id u32, time u64, payload


def _protobuf_class(schema_name: str, schema_b64: str):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class FoxgloveClient:
    def __init__(self, url: str, open_timeout: float = 10.0, sock=None):
        """`sock`: a socket connected to the server already (e.g. with a small buffer)."""
        self.ws = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=open_timeout,
                          max_size=None, sock=sock).__enter__()
        self.subprotocol = self.ws.subprotocol
        self.server_info = None
        self.channels: dict[int, dict] = {}          # channel id -> the advertised channel
        self._subscriptions: dict[int, dict] = {}    # subscription id -> channel
        self._decoders: dict[int, object] = {}

    def close(self) -> None:
        self.ws.__exit__(None, None, None)

    def _on_text(self, msg: dict) -> None:
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["id"]] = ch

    def wait_for_topics(self, topics, timeout: float = 20.0) -> dict[str, dict]:
        """The advertised channels of `topics`, by topic, once all have been advertised."""
        deadline = time.monotonic() + timeout
        while True:
            by_topic = {ch["topic"]: ch for ch in self.channels.values()}
            if all(t in by_topic for t in topics):
                return {t: by_topic[t] for t in topics}
            self.receive(max(0.01, deadline - time.monotonic()))
            if time.monotonic() > deadline:
                raise TimeoutError(f"not advertised: {set(topics) - set(by_topic)}")

    def subscribe(self, channels: list[dict]) -> None:
        subs = []
        for ch in channels:
            sid = len(self._subscriptions) + 1
            self._subscriptions[sid] = ch
            if ch["encoding"] == "protobuf":
                self._decoders[sid] = _protobuf_class(ch["schemaName"], ch["schema"])
            else:
                self._decoders[sid] = json.loads(ch["schema"])
            subs.append({"id": sid, "channelId": ch["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def receive(self, timeout: float):
        """One message: a text op is handled and None returned; a messageData is decoded
        and returned as (topic, log_time_ns, message)."""
        data = self.ws.recv(timeout=timeout)
        if isinstance(data, str):
            self._on_text(json.loads(data))
            return None
        if data[0] != MESSAGE_DATA:
            return None
        sid, log_time = struct.unpack_from("<IQ", data, 1)
        payload = data[13:]
        ch, decoder = self._subscriptions[sid], self._decoders[sid]
        if ch["encoding"] == "protobuf":
            return ch["topic"], log_time, decoder.FromString(payload)
        obj = json.loads(payload)
        jsonschema.validate(obj, decoder)
        return ch["topic"], log_time, obj
