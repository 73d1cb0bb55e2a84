"""The simulator's side of a ground station (docs/ground-station.md, SPEC.md "The run's
parameters"): the GCS stream (each message once, its own sequence numbers) and the answers
to the requests a ground station, or a firmware, makes: parameters, AUTOPILOT_VERSION,
FTP refused. `GcsRelay` (quadarm_sitl.wire.pair) brings the stream out of a namespace."""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink2

from quadarm_iface.mavlink_wire import make_mav
from quadarm_iface.parameters import (PARAMETERS, autopilot_version_message, param_index,
                                      param_value_message)

from quadarm_sitl.wire.links import GroundStationLink


# what the simulator answers (from the ground station, and from the controller)
REQUESTS = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "COMMAND_LONG",
            "FILE_TRANSFER_PROTOCOL")
FTP_NAK, FTP_ERR_UNKNOWN_COMMAND = 129, 7      # MAVLink FTP: no file server here


def _package_version() -> str:
    try:
        from importlib.metadata import version
        return version("quadarm-sitl")
    except Exception:          # noqa: BLE001 - not installed: a source tree
        return "0.0.0"


def answers(msg, own: tuple[int, int], values: tuple[float, ...]) -> list:
    """The messages that answer a request addressed to the vehicle (`own` system /
    component id, or 0 for all): PARAM_VALUE for each parameter on PARAM_REQUEST_LIST, for
    the one named on PARAM_REQUEST_READ and on PARAM_SET (read-only: the value unchanged);
    on COMMAND_LONG MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION) or
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES a COMMAND_ACK (accepted) and AUTOPILOT_VERSION,
    on any other command a COMMAND_ACK (unsupported); a MAVLink FTP request gets a NAK
    (unknown command: there is no file server, so that a ground station that tries FTP for
    the parameters falls back to PARAM_REQUEST_LIST at once). Nothing for anything else."""
    kind = msg.get_type()
    if kind not in REQUESTS or msg.target_system not in (0, own[0]) \
            or msg.target_component not in (0, own[1]):
        return []
    if kind == "FILE_TRANSFER_PROTOCOL":
        return _ftp_nak(msg)
    if kind == "PARAM_REQUEST_LIST":
        return [param_value_message(i, values) for i in range(len(PARAMETERS))]
    if kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
        i = param_index(msg)
        return [] if i is None else [param_value_message(i, values)]
    wants_version = (
        (msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE
         and round(msg.param1) == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        or (msg.command == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
            and round(msg.param1) == 1))
    ack = mavlink2.MAVLink_command_ack_message(
        msg.command, mavlink2.MAV_RESULT_ACCEPTED if wants_version
        else mavlink2.MAV_RESULT_UNSUPPORTED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
    return [ack, autopilot_version_message(_package_version())] if wants_version else [ack]


def _ftp_nak(msg) -> list:
    seq, session, opcode = struct.unpack_from("<HBB", bytes(msg.payload[:4]))
    if opcode >= 128:                    # an ACK or NAK itself: never answered
        return []
    header = struct.pack("<HBBBBBBI", (seq + 1) % 65536, session, FTP_NAK, 1, opcode, 0, 0, 0)
    payload = header + bytes([FTP_ERR_UNKNOWN_COMMAND])
    return [mavlink2.MAVLink_file_transfer_protocol_message(
        0, msg.get_srcSystem(), msg.get_srcComponent(), payload + bytes(251 - len(payload)))]


class GroundStation:
    """The simulator's MAVLink stream to a ground station, on a link of its own
    (GroundStationLink) with its own sequence numbers: a copy of each message of a tick,
    sent once (a lockstep re-send is not copied), and the answers to the ground station's
    requests (`answers`). What it receives never reaches the flight."""

    def __init__(self, link: GroundStationLink, own: tuple[int, int],
                 values: tuple[float, ...], signing_key: bytes | None = None):
        self.link, self.own, self.values = link, own, values
        self.mav = make_mav(*own)
        if signing_key is not None:            # signed as the controller's stream is
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = 3
            self.mav.signing.sign_outgoing = True
        self._rx = make_mav(*own)              # requests: any sender, signed or not
        self._pending: list[bytes] = []
        self.counts = {"copied": 0, "requests": 0, "answered": 0, "ignored": 0,
                       "malformed": 0}

    def fileno(self) -> int:
        return self.link.fileno()

    def _pack(self, msg) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def copy(self, messages) -> None:
        """The GCS copy of a tick's messages, sent by `flush` (packed before the
        controller's copy, so that each message keeps the controller's frame for the log)."""
        self._pending = [self._pack(m) for m in messages]

    def flush(self) -> None:
        for data in self._pending:
            self.link.send(data)
        self.counts["copied"] += len(self._pending)
        self._pending = []

    def serve(self) -> None:
        """Answer what the ground station has sent since the last call."""
        for data in self.link.recv_all():
            try:
                messages = self._rx.parse_buffer(data) or []
            except Exception:                  # noqa: BLE001 - pymavlink raises on some input
                messages = []
                self.counts["malformed"] += 1
            self._rx.buf, self._rx.buf_index = bytearray(), 0
            for m in messages:
                if m.get_type() == "BAD_DATA":
                    self.counts["malformed"] += 1
                    continue
                out = answers(m, self.own, self.values)
                self.counts["requests" if m.get_type() in REQUESTS else "ignored"] += 1
                for reply in out:
                    self.link.send(self._pack(reply))
                self.counts["answered"] += len(out)

    def accounts(self) -> dict:
        return dict(self.counts, sent=self.link.sent, dropped=self.link.dropped,
                    foreign_datagrams=self.link.foreign)

    def close(self) -> None:
        self.link.close()
