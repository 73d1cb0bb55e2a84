"""Desired end-effector trajectories x_e,d(t) = [p_e,d (world z-up), phi_e,d (ZYX)] and rates.

Both kinds start at the EE's initial pose and move on a time law s(tau), tau in [0, 1]:
- helix: circular helix about the world z axis, centre one radius behind the start along
  world x, `turns` turns rising `pitch_m_per_turn` each; the EE Euler angles change by
  `ee_euler_change_rad` on the same law (the paper's task);
- waypoints: pose offsets from the start, each segment on its own time law.
After the move the pose is held (hover).
"""

from __future__ import annotations

import math

import numpy as np

from quadarm_sitl.config import Trajectory


def time_law(kind: str, tau: float) -> tuple[float, float]:
    """s(tau) and ds/dtau; quintic: 10 tau^3 - 15 tau^4 + 6 tau^5 (zero rate and accel at ends)."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    if kind == "linear":
        return tau, 1.0
    return (tau ** 3 * (10 - 15 * tau + 6 * tau * tau),
            30 * tau * tau * (1 - tau) ** 2)


class DesiredTrajectory:
    def __init__(self, spec: Trajectory, ee_start_p_world_m, ee_start_euler_zyx_rad):
        self.spec = spec
        self.p0 = np.asarray(ee_start_p_world_m, float)
        self.e0 = np.asarray(ee_start_euler_zyx_rad, float)

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """x_e,d(t) (6) and its time derivative (6)."""
        spec = self.spec
        if spec.type == "helix":
            return self._helix(t_s)
        return self._waypoints(t_s)

    def _helix(self, t_s: float):
        """A circle of radius r about a vertical axis one radius behind the start (world
        -x), rising `pitch_m_per_turn` a turn, on the time law s(t); the EE angles change
        by `ee_euler_change_rad` on the same law."""
        spec = self.spec
        T = spec.move_duration_s
        s, ds = time_law(spec.time_law, (t_s - spec.start_s) / T)
        s_dot = ds / T
        r, w = spec.radius_m, 2 * math.pi * spec.turns
        rise = spec.pitch_m_per_turn * spec.turns
        angle = w * s
        circle = np.array([r * math.cos(angle) - r, r * math.sin(angle), rise * s])
        circle_rate = np.array([-r * w * math.sin(angle), r * w * math.cos(angle), rise]) * s_dot
        turn = np.asarray(spec.ee_euler_change_rad, float)
        x = np.concatenate([self.p0 + circle, self.e0 + turn * s])
        x_dot = np.concatenate([circle_rate, turn * s_dot])
        return x, x_dot

    def _waypoints(self, t_s: float):
        spec = self.spec
        prev_t, prev = spec.start_s, np.zeros(6)
        for row in spec.waypoints:
            t1, target = row[0], np.asarray(row[1:])
            if t_s < t1:
                T = t1 - prev_t
                s, ds = time_law(spec.time_law, (t_s - prev_t) / T)
                off = prev + (target - prev) * s
                rate = (target - prev) * ds / T
                return np.concatenate([self.p0, self.e0]) + off, rate
            prev_t, prev = t1, target
        return np.concatenate([self.p0, self.e0]) + prev, np.zeros(6)
