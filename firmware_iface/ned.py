"""The wire's frames and ours: MAVLink's NED world and FRD body against the z-up world
(ENU: x east, y north, z up; or NWU) and the FLU body of the plant, the controller and the
contract (quadarm_iface.frames). Positions and rates map by a fixed matrix; an attitude as
ZYX angles goes through its rotation, R_ned_frd = A R_world_flu F."""

from __future__ import annotations

import numpy as np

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
