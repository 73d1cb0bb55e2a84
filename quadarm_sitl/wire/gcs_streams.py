"""What a ground station gets beyond the controller's messages (docs/ground-station.md):
the vehicle's HEARTBEAT in ArduPilot's convention, and the streams MAVSDK and
QGroundControl expect, made from the pose samples the controller gets (the NED world, FRD
body of the wire) and from documented constants.

The convention is ArduPilot's (a copter): the wire already sends its INT32 parameters in
the C-cast encoding and the mode GUIDED as ArduCopter numbers it (4), and MAVSDK and
QGroundControl decode both only for a vehicle whose HEARTBEAT says
MAV_AUTOPILOT_ARDUPILOTMEGA; MAVProxy reads them so already. The controller's link keeps
SPEC.md's HEARTBEAT (MAV_AUTOPILOT_GENERIC).
"""

from __future__ import annotations

import hashlib
import math

from pymavlink.dialects.v20 import common as mavlink2

from quadarm_iface.mavlink_wire import VEHICLE_BASE_MODE, VEHICLE_CUSTOM_MODE

GCS_AUTOPILOT = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA

# The world origin on the globe: a documented constant (not a survey), near the paper's
# authors' university in Potenza. Home is the world origin.
ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M = 40.64, 15.80, 800.0
WGS84_A_M, WGS84_E2 = 6378137.0, 6.69437999014e-3

# SYS_STATUS: the sensors an onboard pose estimate needs (GPS: the global position, which
# is the pose sample placed at the origin), and the control loops the controller closes;
# all present, enabled and healthy all run long. The battery: the Pelican's 3-cell LiPo at
# its nominal voltage, full, current unknown.
SENSORS = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
           | mavlink2.MAV_SYS_STATUS_SENSOR_VISION_POSITION
           | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink2.MAV_SYS_STATUS_AHRS
           | mavlink2.MAV_SYS_STATUS_PREARM_CHECK)
# No geofence: none present, and none breached (its health bit set, as ArduPilot reports
# an unconfigured fence; MAVProxy says "fence breach" otherwise).
HEALTHY = SENSORS | mavlink2.MAV_SYS_STATUS_GEOFENCE
BATTERY_MV, BATTERY_REMAINING_PCT = 11100, 100


def heartbeat():
    """The vehicle's HEARTBEAT as the ground station gets it: the controller's (SPEC.md),
    with the autopilot ArduPilot's."""
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, GCS_AUTOPILOT, VEHICLE_BASE_MODE, VEHICLE_CUSTOM_MODE,
        mavlink2.MAV_STATE_ACTIVE, 3)


# WGS-84's radii of curvature at the origin: the meridian's and the prime vertical's
_S2 = math.sin(math.radians(ORIGIN_LAT_DEG)) ** 2
MERIDIAN_M = WGS84_A_M * (1 - WGS84_E2) / (1 - WGS84_E2 * _S2) ** 1.5
PARALLEL_M = WGS84_A_M / math.sqrt(1 - WGS84_E2 * _S2) * math.cos(math.radians(ORIGIN_LAT_DEG))


def geodetic(p_ned_m) -> tuple[float, float, float]:
    """Latitude, longitude (deg) and altitude (m above mean sea level) of a NED position
    about the origin: the plane tangent at the origin, WGS-84's radii of curvature there
    (to 1e-6 over the few hundred metres a flight spans)."""
    north, east, down = (float(v) for v in p_ned_m)
    return (ORIGIN_LAT_DEG + math.degrees(north / MERIDIAN_M),
            ORIGIN_LON_DEG + math.degrees(east / PARALLEL_M),
            ORIGIN_ALT_M - down)


def quaternion_frd(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """w, x, y, z of the FRD body in the NED world, from ZYX Euler angles."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _clamp16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


def pose_streams(attitude, local_position) -> list:
    """ATTITUDE_QUATERNION and GLOBAL_POSITION_INT of one pose sample (its ATTITUDE and
    LOCAL_POSITION_NED)."""
    a, p = attitude, local_position
    q = quaternion_frd(a.roll, a.pitch, a.yaw)
    lat, lon, alt = geodetic((p.x, p.y, p.z))
    heading_cdeg = round(math.degrees(a.yaw) * 100) % 36000
    return [
        mavlink2.MAVLink_attitude_quaternion_message(
            a.time_boot_ms, *q, a.rollspeed, a.pitchspeed, a.yawspeed),
        mavlink2.MAVLink_global_position_int_message(
            p.time_boot_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3),
            round(-p.z * 1e3), _clamp16(p.vx * 100), _clamp16(p.vy * 100),
            _clamp16(p.vz * 100), heading_cdeg)]


def home_position():
    """Home: the world origin, level."""
    return mavlink2.MAVLink_home_position_message(
        round(ORIGIN_LAT_DEG * 1e7), round(ORIGIN_LON_DEG * 1e7), round(ORIGIN_ALT_M * 1e3),
        0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0)


def status_streams() -> list:
    """SYS_STATUS, EXTENDED_SYS_STATE (in the air, all run long: the flight starts
    hovering) and HOME_POSITION, with each HEARTBEAT of sim time."""
    return [mavlink2.MAVLink_sys_status_message(
                SENSORS, SENSORS, HEALTHY, 0, BATTERY_MV, -1, BATTERY_REMAINING_PCT,
                0, 0, 0, 0, 0, 0),
            mavlink2.MAVLink_extended_sys_state_message(
                mavlink2.MAV_VTOL_STATE_UNDEFINED, mavlink2.MAV_LANDED_STATE_IN_AIR),
            home_position()]


def vehicle_uid(system_id: int) -> int:
    """AUTOPILOT_VERSION's uid: the first 8 bytes of SHA-256 of the vehicle's name and
    system id (the same in every run; no two system ids alike)."""
    digest = hashlib.sha256(f"quadarm-sitl vehicle {system_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little")
