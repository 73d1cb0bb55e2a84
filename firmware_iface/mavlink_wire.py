"""MAVLink 2 side of the wire (common dialect, pymavlink): messages, frames, codecs.

Simulator -> controller: ATTITUDE and LOCAL_POSITION_NED on each pose sample (25 Hz),
HEARTBEAT at 1 Hz (MAV_TYPE_QUADROTOR, GUIDED and armed); PARAM_VALUE (the run's read-only
PARAMETERS) and AUTOPILOT_VERSION when asked. Controller -> simulator: HIL_ACTUATOR_CONTROLS
each control tick, rotor i thrust = controls[i-1] * thrust_full_scale_n (eq. 15 numbering),
time_usec = the sim time of the tick it answers; and its own HEARTBEAT. (Its telemetry,
DEBUG_FLOAT_ARRAY: quadarm_iface.telemetry; its failure, STATUSTEXT: quadarm_iface.status_text.)
On the wire the frames are MAVLink's: NED world, FRD body. Internally the world is z-up
(ENU: x east, y north, z up; or NWU) and the body FLU; conversions below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from .frames import rotation_from_zyx, zyx_from_rotation

# R_ned_world for the supported z-up worlds; R_flu_frd for the body.
_NED_FROM_WORLD = {
    "enu": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    "nwu": np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
}
_FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0])


class NedConversion:
    """z-up world / FLU body <-> NED / FRD."""

    def __init__(self, world: str = "enu"):
        if world not in _NED_FROM_WORLD:
            raise ValueError(f"world frame {world!r}: one of {', '.join(_NED_FROM_WORLD)}")
        self.A = _NED_FROM_WORLD[world]

    def position_to_ned(self, p_world_m) -> np.ndarray:
        return self.A @ np.asarray(p_world_m, float)

    def position_from_ned(self, p_ned_m) -> np.ndarray:
        return self.A.T @ np.asarray(p_ned_m, float)

    def euler_to_ned(self, euler_zyx_rad) -> np.ndarray:
        """ZYX [yaw, pitch, roll] of FLU in the world -> [yaw, pitch, roll] of FRD in NED."""
        R_ned_frd = self.A @ rotation_from_zyx(euler_zyx_rad) @ _FLU_FROM_FRD
        return zyx_from_rotation(R_ned_frd)

    def euler_from_ned(self, euler_ned_zyx_rad) -> np.ndarray:
        R_world_flu = self.A.T @ rotation_from_zyx(euler_ned_zyx_rad) @ _FLU_FROM_FRD.T
        return zyx_from_rotation(R_world_flu)

    def body_rate_to_frd(self, omega_flu) -> np.ndarray:
        return _FLU_FROM_FRD.T @ np.asarray(omega_flu, float)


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


# The vehicle's read-only parameters (MAVLink parameter protocol, PARAM_VALUE): the run's
# rates and ids, for a ground station and for a firmware that has no access to the run's
# configuration. Integers are sent as MAV_PARAM_TYPE_INT32 with the value as a float
# (C-cast encoding, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), rates as REAL32.
PARAMETERS = (   # (name, type, what)
    ("QS_CTRL_HZ", mavlink2.MAV_PARAM_TYPE_REAL32, "control rate (Hz): one tick each 1/rate"),
    ("QS_POSE_HZ", mavlink2.MAV_PARAM_TYPE_REAL32, "pose sample rate (Hz)"),
    ("QS_JOINT_HZ", mavlink2.MAV_PARAM_TYPE_REAL32, "joint sample rate (Hz)"),
    ("QS_DT_US", mavlink2.MAV_PARAM_TYPE_INT32, "control period dt (us)"),
    ("QS_RUN_TICKS", mavlink2.MAV_PARAM_TYPE_INT32, "ticks of the run (the EndOfRun Tick)"),
    ("QS_SIM_SYSID", mavlink2.MAV_PARAM_TYPE_INT32, "simulator system id"),
    ("QS_SIM_COMPID", mavlink2.MAV_PARAM_TYPE_INT32, "simulator component id"),
    ("QS_CTL_SYSID", mavlink2.MAV_PARAM_TYPE_INT32, "controller system id"),
    ("QS_CTL_COMPID", mavlink2.MAV_PARAM_TYPE_INT32, "controller component id"),
    ("QS_THRUST_FS", mavlink2.MAV_PARAM_TYPE_REAL32, "thrust_full_scale_n (N per control 1.0)"),
    ("QS_TELEMETRY", mavlink2.MAV_PARAM_TYPE_INT32, "1: the telemetry is part of the answer"),
)
PARAM_NAMES = tuple(name for name, _t, _w in PARAMETERS)


def parameter_values(control_hz: float, pose_hz: float, joint_hz: float, dt_us: int,
                     run_ticks: int, ids: "MavlinkIds", thrust_full_scale_n: float,
                     telemetry: bool) -> tuple[float, ...]:
    """The values of PARAMETERS, in its order."""
    return (float(control_hz), float(pose_hz), float(joint_hz), float(dt_us), float(run_ticks),
            float(ids.sim_system), float(ids.sim_component), float(ids.controller_system),
            float(ids.controller_component), float(thrust_full_scale_n), float(bool(telemetry)))


def param_value_message(index: int, values: tuple[float, ...]):
    name, kind, _what = PARAMETERS[index]
    return mavlink2.MAVLink_param_value_message(name.encode(), values[index], kind,
                                                len(PARAMETERS), index)


def param_index(msg) -> int | None:
    """The parameter a PARAM_REQUEST_READ or PARAM_SET names (by index when
    PARAM_REQUEST_READ's param_index >= 0, else by param_id), None when none."""
    index = getattr(msg, "param_index", -1)
    if index >= 0:
        return index if index < len(PARAMETERS) else None
    name = msg.param_id
    name = (name.decode(errors="replace") if isinstance(name, bytes) else name).rstrip("\0")
    return PARAM_NAMES.index(name) if name in PARAM_NAMES else None


def autopilot_version_message(version: str = "0.1.0"):
    """AUTOPILOT_VERSION: MAVLink 2 and C-cast parameters; flight_sw_version the package
    version as 0xMMmmpp00 + FIRMWARE_VERSION_TYPE_OFFICIAL."""
    parts = [int(p) if p.isdigit() else 0 for p in (version.split(".") + ["0", "0"])[:3]]
    sw = (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | \
        mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL
    caps = (mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    return mavlink2.MAVLink_autopilot_version_message(
        caps, sw, 0, 0, 0, b"quadarm\0", bytes(8), bytes(8), 0, 0, 0)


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

    def encode(self, msg) -> bytes:
        """Pack without counting it as sent (a message that may never go out)."""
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
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256     # what MAVLink.send() would do
        return data

    def parse(self, datagram: bytes) -> list:
        """Messages of one datagram this side accepts (and the peer's HEARTBEATs);
        everything else is counted and dropped."""
        out = []
        if not datagram:           # an empty datagram is no frame at all
            self.counters.malformed += 1
            return out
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
        # a partial frame left in the parser's buffer is a truncated datagram
        if len(self._rx.buf) - self._rx.buf_index > 0:
            self.counters.malformed += 1
            self._rx.buf = bytearray()
            self._rx.buf_index = 0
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
