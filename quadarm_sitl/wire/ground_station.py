"""The simulator's side of a ground station (docs/ground-station.md, SPEC.md "The run's
parameters"): the GCS stream (each message once, its own sequence numbers, the streams of
quadarm_sitl.wire.gcs_streams) and the answers to the requests a ground station, or a
firmware, makes: parameters, AUTOPILOT_VERSION, FTP refused; a ground station also gets
answers to COMMAND_INT, HOME_POSITION requests and refused parameter writes. `GcsRelay`
(quadarm_sitl.wire.pair) brings the stream out of a namespace."""

from __future__ import annotations

import struct
import time

from pymavlink.dialects.v20 import common as mavlink2

from quadarm_iface.mavlink_wire import make_mav
from quadarm_iface.parameters import (PARAMETERS, autopilot_version_message, param_index,
                                      param_value_message)

from quadarm_sitl.code_version import code_version
from quadarm_sitl.wire import gcs_streams
from quadarm_sitl.wire.links import GroundStationLink


# what the simulator answers (from the ground station, and from the controller)
REQUESTS = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "COMMAND_LONG",
            "FILE_TRANSFER_PROTOCOL")
# what the simulator answers a ground station beyond those
GCS_REQUESTS = (*REQUESTS, "COMMAND_INT")
FTP_NAK, FTP_ERR_UNKNOWN_COMMAND = 129, 7      # MAVLink FTP: no file server here
HEARTBEAT_WALL_S = 1.0      # a ground station's HEARTBEATs at least this often, wall time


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


def gcs_answers(msg, own: tuple[int, int], values: tuple[float, ...]) -> list:
    """What a ground station's request gets: `answers`, with COMMAND_INT answered as
    COMMAND_LONG is; MAV_CMD_REQUEST_MESSAGE(HOME_POSITION) and MAV_CMD_GET_HOME_POSITION
    a COMMAND_ACK (accepted) and HOME_POSITION; a PARAM_SET the PARAM_VALUE unchanged and a
    PARAM_ERROR (read only); AUTOPILOT_VERSION with the vehicle's identity (the code's
    SHA-256 as its custom version, a uid of its own)."""
    kind = msg.get_type()
    if kind not in GCS_REQUESTS or msg.target_system not in (0, own[0]) \
            or msg.target_component not in (0, own[1]):
        return []
    if kind in ("COMMAND_LONG", "COMMAND_INT"):
        if (msg.command == mavlink2.MAV_CMD_GET_HOME_POSITION
                or (msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE
                    and round(msg.param1) == mavlink2.MAVLINK_MSG_ID_HOME_POSITION)):
            return [_ack(msg, mavlink2.MAV_RESULT_ACCEPTED), gcs_streams.home_position()]
        out = answers(_as_command_long(msg), own, values)
        return [_identity(own) if m.get_type() == "AUTOPILOT_VERSION" else m for m in out]
    out = answers(msg, own, values)
    if kind == "PARAM_SET" and out:
        out.append(mavlink2.MAVLink_param_error_message(
            msg.get_srcSystem(), msg.get_srcComponent(), out[0].param_id.encode(),
            out[0].param_index, mavlink2.MAV_PARAM_ERROR_READ_ONLY))
    return out


def _ack(msg, result: int):
    return mavlink2.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                msg.get_srcComponent())


def _as_command_long(msg):
    """A COMMAND_INT as the COMMAND_LONG of the same command and parameters (x, y, z as
    params 5 to 7), from the same sender."""
    if msg.get_type() == "COMMAND_LONG":
        return msg
    long = mavlink2.MAVLink_command_long_message(
        msg.target_system, msg.target_component, msg.command, 0, msg.param1, msg.param2,
        msg.param3, msg.param4, float(msg.x), float(msg.y), float(msg.z))
    long._header = msg._header
    return long


def _identity(own: tuple[int, int]):
    return autopilot_version_message(
        _package_version(), bytes.fromhex(code_version()["source_sha256"][:16]),
        gcs_streams.vehicle_uid(own[0]))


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
        self._heartbeat_wall = -HEARTBEAT_WALL_S       # when the last HEARTBEAT went out
        self.counts = {"copied": 0, "requests": 0, "answered": 0, "ignored": 0,
                       "malformed": 0, "heartbeats_by_wall_time": 0}

    def fileno(self) -> int:
        return self.link.fileno()

    def _pack(self, msg) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def copy(self, messages) -> None:
        """The GCS copy of a tick's messages, sent by `flush` (packed before the
        controller's copy, so that each message keeps the controller's frame for the log):
        the HEARTBEAT as a ground station reads it and SYS_STATUS, EXTENDED_SYS_STATE and
        HOME_POSITION with it; each pose sample with its ATTITUDE_QUATERNION and
        GLOBAL_POSITION_INT."""
        out = []
        sample = {}
        for m in messages:
            kind = m.get_type()
            if kind == "HEARTBEAT":
                out += [gcs_streams.heartbeat(), *gcs_streams.status_streams()]
                self._heartbeat_wall = time.monotonic()
                continue
            out.append(m)
            if kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
                sample[kind] = m
        if len(sample) == 2:
            out += gcs_streams.pose_streams(sample["ATTITUDE"], sample["LOCAL_POSITION_NED"])
        self._pending = [self._pack(m) for m in out]

    def flush(self) -> None:
        for data in self._pending:
            self.link.send(data)
        self.counts["copied"] += len(self._pending)
        self._pending = []
        self._heartbeat_if_due()

    def _heartbeat_if_due(self) -> None:
        """A HEARTBEAT by wall time too: a lockstep run slower than real time (or one that
        waits for its controller) keeps the ground station's link alive."""
        now = time.monotonic()
        if now - self._heartbeat_wall >= HEARTBEAT_WALL_S:
            self._heartbeat_wall = now
            self.link.send(self._pack(gcs_streams.heartbeat()))
            self.counts["heartbeats_by_wall_time"] += 1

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
                out = gcs_answers(m, self.own, self.values)
                self.counts["requests" if m.get_type() in GCS_REQUESTS else "ignored"] += 1
                for reply in out:
                    self.link.send(self._pack(reply))
                self.counts["answered"] += len(out)
        if not self._pending:        # a tick's copy is packed: its sequence numbers go first
            self._heartbeat_if_due()

    def accounts(self) -> dict:
        return dict(self.counts, sent=self.link.sent, dropped=self.link.dropped,
                    foreign_datagrams=self.link.foreign)

    def close(self) -> None:
        self.link.close()
