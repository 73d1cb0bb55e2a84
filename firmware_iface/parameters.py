"""The vehicle's answers to what a ground station, or the controller, asks over MAVLink:
its read-only parameters (the parameter protocol: PARAM_VALUE) and AUTOPILOT_VERSION."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from .mavlink_wire import MavlinkIds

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
                     run_ticks: int, ids: MavlinkIds, thrust_full_scale_n: float,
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


def autopilot_version_message(version: str = "0.1.0", custom_version: bytes = b"quadarm\0",
                              uid: int = 0):
    """AUTOPILOT_VERSION: MAVLink 2 and C-cast parameters; flight_sw_version the package
    version as 0xMMmmpp00 + FIRMWARE_VERSION_TYPE_OFFICIAL; `custom_version` (8 bytes) and
    `uid` as given (SPEC.md's: "quadarm\0" and 0)."""
    parts = [int(p) if p.isdigit() else 0 for p in (version.split(".") + ["0", "0"])[:3]]
    sw = (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | \
        mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL
    caps = (mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    return mavlink2.MAVLink_autopilot_version_message(
        caps, sw, 0, 0, 0, custom_version, bytes(8), bytes(8), 0, 0, uid)
