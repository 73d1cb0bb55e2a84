"""MAVLink 2 side of the wire (common dialect, pymavlink): messages, frames, codecs.

Simulator -> controller: ATTITUDE and LOCAL_POSITION_NED on each pose sample (25 Hz),
HEARTBEAT at 1 Hz (MAV_TYPE_QUADROTOR, GUIDED and armed); PARAM_VALUE (the run's read-only
quadarm_iface.parameters) and AUTOPILOT_VERSION when asked. Controller -> simulator: HIL_ACTUATOR_CONTROLS
each control tick, rotor i thrust = controls[i-1] * thrust_full_scale_n (eq. 15 numbering),
time_usec = the sim time of the tick it answers; and its own HEARTBEAT. (Its telemetry,
DEBUG_FLOAT_ARRAY: quadarm_iface.telemetry; its failure, STATUSTEXT: quadarm_iface.status_text.)
On the wire the frames are MAVLink's: NED world, FRD body (conversions from the z-up world
and the FLU body: quadarm_iface.ned).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from quadarm_iface import mavlink_frames

@dataclass(frozen=True)
class MavlinkIds:
    sim_system: int = 1
    sim_component: int = 1        # MAV_COMP_ID_AUTOPILOT1: the vehicle
    controller_system: int = 1
    controller_component: int = 191   # MAV_COMP_ID_ONBOARD_COMPUTER


def make_mav(system: int, component: int) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.robust_parsing = True     # bad frames come back as MAVLink_bad_data, not exceptions
    return mav


# The vehicle's HEARTBEAT: armed, flown by commands from outside (the controller over the
# wire: GUIDED), hardware-in-the-loop (the plant is simulated), and a custom mode. For
# MAV_TYPE_QUADROTOR heartbeats pymavlink's mode_string_v10 (MAVProxy's mode) reads
# custom_mode in ArduCopter's numbering, where 4 is "GUIDED".
VEHICLE_BASE_MODE = (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                     | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
                     | mavlink2.MAV_MODE_FLAG_HIL_ENABLED
                     | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)         # 169
VEHICLE_CUSTOM_MODE = 4          # "GUIDED"


@dataclass
class LinkCounters:
    sent: int = 0                 # data messages (HEARTBEATs apart)
    heartbeat_sent: int = 0
    received: int = 0
    malformed: int = 0            # bad CRC, truncated, unparsable
    unexpected_sender: int = 0    # wrong system / component id
    unknown: int = 0              # valid MAVLink, not a message this side consumes
    heartbeat: int = 0            # the peer's HEARTBEATs
    mavlink1: int = 0             # MAVLink 1 frames (the link is MAVLink 2 only)
    bad_signature: int = 0        # signing on: unsigned, wrongly signed or replayed

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class MavlinkCodec:
    """Pack our messages and parse datagrams, counting what is rejected."""

    def __init__(self, system: int, component: int, peer: tuple[int, int],
                 accept: tuple[str, ...], signing_key: bytes | None = None, link_id: int = 0):
        """With `signing_key` (32 bytes) every message sent is signed (MAVLink 2 signing,
        pymavlink's) and every message received must be, with a newer timestamp."""
        self.mav = make_mav(system, component)
        self._rx = make_mav(system, component)
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self._rx.signing.secret_key = signing_key
        self.peer = peer
        self.accept = set(accept)
        self.counters = LinkCounters()
        self._frames_by_struct = signing_key is None   # unsigned: mavlink_frames' codec

    def encode(self, msg) -> bytes:
        """Pack without counting it as sent (a message that may never go out)."""
        if self._frames_by_struct:
            return mavlink_frames.pack_frame(msg, self.mav.seq, self.mav.srcSystem,
                                             self.mav.srcComponent)
        return msg.pack(self.mav)

    def restart_sequence(self) -> None:
        """Start the link's sequence numbers and the count of HEARTBEATs sent afresh (the
        accounts of a run start at tick 0, not with the discovery before it)."""
        self.mav.seq = 0
        self.counters.heartbeat_sent = 0

    def pack(self, msg) -> bytes:
        if msg.get_type() == "HEARTBEAT":
            self.counters.heartbeat_sent += 1
        else:
            self.counters.sent += 1
        data = self.encode(msg)
        self.mav.seq = (self.mav.seq + 1) % 256     # what MAVLink.send() would do
        return data

    def parse(self, datagram: bytes) -> list:
        """Messages of one datagram this side accepts (and the peer's HEARTBEATs);
        everything else is counted and dropped."""
        out = []
        if not datagram:           # an empty datagram is no frame at all
            self.counters.malformed += 1
            return out
        if self._frames_by_struct and (messages := mavlink_frames.parse_frames(datagram)):
            return self._accepted(messages)
        signing = self._rx.signing
        streams_before = dict(signing.stream_timestamps) if signing.secret_key else None
        try:
            messages = self._rx.parse_buffer(datagram) or []
        except Exception:          # pymavlink raises on some malformed input
            self.counters.malformed += 1
            return out
        if streams_before is not None and not any(
                m.get_type() != "BAD_DATA" for m in messages):
            # pymavlink records a stream's timestamp before it checks the signature, so a
            # forged message with a future timestamp would lock the real sender out:
            # forget what a datagram without one good message did to the timestamps.
            signing.stream_timestamps.clear()
            signing.stream_timestamps.update(streams_before)
        out = self._accepted(messages)
        # a partial frame left in the parser's buffer is a truncated datagram
        if len(self._rx.buf) - self._rx.buf_index > 0:
            self.counters.malformed += 1
            self._rx.buf = bytearray()
            self._rx.buf_index = 0
        return out

    def _accepted(self, messages: list) -> list:
        """The messages this side accepts (and the peer's HEARTBEATs), the rest counted."""
        out = []
        for m in messages:
            if isinstance(m, mavlink2.MAVLink_bad_data) or m.get_type() == "BAD_DATA":
                if "signature" in str(getattr(m, "reason", "")).lower():
                    self.counters.bad_signature += 1
                else:
                    self.counters.malformed += 1
            elif m.get_msgbuf()[:1] == b"\xfe":
                self.counters.mavlink1 += 1
            elif m.get_type().startswith("UNKNOWN_"):
                self.counters.unknown += 1          # a message id outside the dialect
            elif (m.get_srcSystem(), m.get_srcComponent()) != self.peer:
                self.counters.unexpected_sender += 1
            elif m.get_type() == "HEARTBEAT":
                self.counters.heartbeat += 1
                out.append(m)
            elif m.get_type() not in self.accept:
                self.counters.unknown += 1
            else:
                self.counters.received += 1
                out.append(m)
        return out

    # simulator -> controller -------------------------------------------------
    @staticmethod
    def attitude(time_boot_ms: int, euler_ned_zyx_rad, omega_frd_rad_s):
        yaw, pitch, roll = (float(v) for v in euler_ned_zyx_rad)
        p, q, r = (float(v) for v in omega_frd_rad_s)
        return mavlink2.MAVLink_attitude_message(time_boot_ms, roll, pitch, yaw, p, q, r)

    @staticmethod
    def local_position(time_boot_ms: int, p_ned_m, v_ned_m_s):
        x, y, z = (float(v) for v in p_ned_m)
        vx, vy, vz = (float(v) for v in v_ned_m_s)
        return mavlink2.MAVLink_local_position_ned_message(time_boot_ms, x, y, z, vx, vy, vz)

    @staticmethod
    def heartbeat(vehicle: bool):
        """The vehicle's: base_mode VEHICLE_BASE_MODE, custom_mode VEHICLE_CUSTOM_MODE (a mode
        a ground station names); the controller's: base_mode and custom_mode 0."""
        if vehicle:
            return mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_GENERIC,
                VEHICLE_BASE_MODE, VEHICLE_CUSTOM_MODE, mavlink2.MAV_STATE_ACTIVE, 3)
        return mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID,
            0, 0, mavlink2.MAV_STATE_ACTIVE, 3)

    # controller -> simulator -------------------------------------------------
    @staticmethod
    def actuator_controls(time_usec: int, rotor_thrust_n, full_scale_n: float):
        controls = [0.0] * 16
        for i, f in enumerate(rotor_thrust_n):
            controls[i] = float(f) / full_scale_n
        return mavlink2.MAVLink_hil_actuator_controls_message(time_usec, controls, 0, 0)
