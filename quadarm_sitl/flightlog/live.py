"""The live view: the flight log's own stream, while it is written, to Foxglove over its
WebSocket protocol (subprotocol foxglove.websocket.v1; the server is foxglove-sdk's).

The recorder (recorder.py) hands every message it writes, with its log time (sim time),
to its live sink as well: the same topics, the same schemas, the same bytes as the MCAP
(docs/live.md). Nothing is encoded for the live view that a client has not subscribed to,
and nothing waits for a client:
- `LiveView` hosts the server in this process. foxglove-sdk keeps a queue of
  BACKLOG_MESSAGES a client and drops the oldest message when it is full; its own threads
  do the sending, so a slow or stalled client costs the flight a dropped frame, never a
  wait.
- A wire run's simulator lives in a private network namespace (quadarm_sitl.wire.pair),
  where a server on 127.0.0.1 cannot be reached from the host: there `LiveRelay` hosts
  the server in the `run` process (the host's namespace) and the simulator's `LiveFeed`
  writes to it over an AF_UNIX datagram socketpair, without waiting: a datagram that finds
  the socket full is dropped, as a full client queue drops in foxglove-sdk (the log, not
  the live view, is the flight's record). The relay tells the feed which topics a client
  has subscribed to, so that the feed sends only those.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from typing import NamedTuple

from quadarm_sitl.wire.relay import SocketpairRelay

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
BACKLOG_MESSAGES = 512     # a client's queue in foxglove-sdk: ~0.5 s of the busiest topics
SERVER_NAME = "quadarm-sitl"

_ADVERTISE, _MESSAGE, _WANTED = b"A", b"M", b"W"
_HEADER = struct.Struct("<cHq")        # kind, topic number, log time (ns)
POLL_EVERY_S = 0.05                    # the feed reads the relay's subscriptions this often


def layout_path():
    """The Foxglove layout shipped with the package (docs/live.md)."""
    from importlib.resources import files
    return files("quadarm_sitl") / "data" / "foxglove_layout.json"


class ChannelSpec(NamedTuple):
    """A topic as the log registers it: its message encoding and its schema."""
    message_encoding: str      # "json" or "protobuf"
    schema_name: str
    schema_encoding: str       # "jsonschema" or "protobuf"
    schema_data: bytes


class LiveError(RuntimeError):
    """The live view's server could not start (the port taken, a bad host)."""


class _Subscriptions:
    """foxglove-sdk's ServerListener: which topics at least one client subscribes to."""

    def __init__(self, on_change=None):
        self._count: dict[str, int] = {}
        self.topics: frozenset[str] = frozenset()
        self._on_change = on_change
        self._lock = threading.Lock()

    def _moved(self, topic: str, by: int) -> None:
        with self._lock:
            self._count[topic] = max(0, self._count.get(topic, 0) + by)
            self.topics = frozenset(t for t, n in self._count.items() if n > 0)
            topics = self.topics
        if self._on_change is not None:
            self._on_change(topics)

    def on_subscribe(self, client, channel) -> None:
        self._moved(channel.topic, +1)

    def on_unsubscribe(self, client, channel) -> None:
        self._moved(channel.topic, -1)


class LiveView:
    """A Foxglove WebSocket server in this process, fed message by message."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, on_change=None):
        import foxglove
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self.subscriptions = _Subscriptions(on_change)
        try:
            self.server = foxglove.start_server(
                name=SERVER_NAME, host=host, port=port, context=self._context,
                server_listener=self.subscriptions, message_backlog_size=BACKLOG_MESSAGES)
        except Exception as exc:            # noqa: BLE001 - foxglove-sdk's own error types
            raise LiveError(f"--live: cannot serve on {host}:{port}: {exc}") from None
        self.host, self.port = host, self.server.port
        self._channels: dict[str, object] = {}

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def advertise(self, topic: str, spec: ChannelSpec) -> None:
        if topic in self._channels:
            return
        fg = self._foxglove
        self._channels[topic] = fg.Channel(
            topic, schema=fg.Schema(name=spec.schema_name, encoding=spec.schema_encoding,
                                    data=spec.schema_data),
            message_encoding=spec.message_encoding, context=self._context)

    def wants(self, topic: str) -> bool:
        return topic in self.subscriptions.topics

    def publish(self, topic: str, log_time_ns: int, data: bytes) -> None:
        if topic in self.subscriptions.topics:
            self._channels[topic].log(data, log_time=log_time_ns)

    def close(self) -> None:
        self.server.stop()


class LiveRelay(SocketpairRelay):
    """The live view's relay: the server (a LiveView) in this process, publishing what
    the simulator's LiveFeed sends down the socketpair (`inner` is the feed's end), and
    telling the feed which topics a client subscribes to."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT):
        super().__init__("live-relay")
        self.view = LiveView(host, port, on_change=self._send_wanted)
        self._topics: list[str] = []
        self.watch(self.outer, self._from_feed)
        self.start()

    def _send_wanted(self, topics) -> None:
        try:
            self.outer.send(_WANTED + json.dumps(sorted(topics)).encode())
        except OSError:                    # the feed's queue full, or gone: it asks again
            pass

    def _from_feed(self, data: bytes, _addr) -> None:
        kind = data[:1]
        if kind == _ADVERTISE:
            topic, spec = json.loads(data[1:])
            self._topics.append(topic)
            self.view.advertise(topic, ChannelSpec(spec[0], spec[1], spec[2],
                                                   bytes.fromhex(spec[3])))
            self._send_wanted(self.view.subscriptions.topics)
        elif kind == _MESSAGE:
            _k, number, log_time = _HEADER.unpack_from(data)
            self.view.publish(self._topics[number], log_time, data[_HEADER.size:])

    def close(self) -> None:
        super().close()
        self.view.close()


class LiveFeed:
    """In the simulator, inside the private namespace: the relay's socketpair end (a
    descriptor passed down, --live-fd). Sends only subscribed topics, never waits."""

    def __init__(self, fd: int):
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM, fileno=fd)
        self._sock.setblocking(False)
        self._number: dict[str, int] = {}
        self._wanted: frozenset[str] = frozenset()
        self._polled_at = 0.0

    def advertise(self, topic: str, spec: ChannelSpec) -> None:
        if topic in self._number:
            return
        self._number[topic] = len(self._number)
        msg = _ADVERTISE + json.dumps([topic, [spec.message_encoding, spec.schema_name,
                                               spec.schema_encoding,
                                               spec.schema_data.hex()]]).encode()
        self._sock.setblocking(True)       # once a topic, before its first message
        try:
            self._sock.settimeout(1.0)
            self._sock.send(msg)
        except OSError:
            pass                           # the relay is gone: nothing more goes out
        finally:
            self._sock.setblocking(False)

    def _poll(self) -> None:
        now = time.monotonic()
        if now - self._polled_at < POLL_EVERY_S:
            return
        self._polled_at = now
        while True:
            try:
                data = self._sock.recv(1 << 16)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._wanted = frozenset()
                return
            if data[:1] == _WANTED:
                self._wanted = frozenset(json.loads(data[1:]))

    def wants(self, topic: str) -> bool:
        self._poll()
        return topic in self._wanted

    def publish(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._poll()
        if topic not in self._wanted:
            return
        try:
            self._sock.send(_HEADER.pack(_MESSAGE, self._number[topic], log_time_ns) + data)
        except OSError:            # the socket full (BlockingIOError) or the relay gone: dropped
            pass

    def close(self) -> None:
        self._sock.close()
