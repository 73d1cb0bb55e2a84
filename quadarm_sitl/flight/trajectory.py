"""Desired end-effector trajectories x_e,d(t) = [p_e,d (world z-up), phi_e,d (ZYX)] and
their first four time derivatives (velocity, acceleration, jerk, snap), all from the same
closed forms (no finite differences).

Every kind starts at the EE's initial pose (and holds it until `start_s`):
- hover: the start pose, held;
- helix: a circular helix about `axis_world` (the paper's task: world z), centre one
  radius from the start against `start_direction_world`, `turns` turns rising
  `pitch_m_per_turn` each along the axis, on a time law s(tau) over `move_duration_s`;
  the EE Euler angles change by `ee_euler_change_rad` on the same law; a vertical circle
  is a helix about a horizontal axis with zero pitch;
- waypoints: pose offsets from the start at given times, through one of three laws:
  `min_jerk` (the default): the minimum-jerk spline through the waypoints: a piecewise
    quintic, C4 at every waypoint it passes, at rest (zero velocity and acceleration) at
    the start, the end and every hold (a waypoint repeated: the pose held between the
    two times). Per coordinate, of all C2 curves through the waypoints at their times
    and at rest at the ends, it minimises the integral of the squared jerk (Flash and
    Hogan 1985; the clamped quintic interpolating spline, de Boor, A Practical Guide to
    Splines, 1978, ch. XIV). With a single waypoint it is the quintic law below;
  `quintic`: each segment on its own quintic law (a stop at every waypoint);
  `linear`: constant velocity on each segment (velocity steps at each waypoint).
After the move the last pose is held.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from quadarm_sitl.config import Trajectory

if TYPE_CHECKING:
    from scipy.interpolate import BSpline

ZERO6 = np.zeros(6)


def time_law(kind: str, tau: float) -> tuple[float, float, float, float, float]:
    """s(tau) and its first four derivatives in tau on [0, 1]; quintic:
    10 tau^3 - 15 tau^4 + 6 tau^5 (zero rate and acceleration at both ends; its jerk
    steps at the ends, so its snap is an impulse there, left out)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    if kind == "linear":
        return tau, 1.0, 0.0, 0.0, 0.0
    return (tau ** 3 * (10 - 15 * tau + 6 * tau * tau),
            30 * tau * tau * (1 - tau) ** 2,
            60 * tau * (1 - tau) * (1 - 2 * tau),
            60 - 360 * tau + 360 * tau * tau,
            720 * tau - 360)


class DesiredTrajectory:
    """The reference of the controller contract: `reference(t_s) -> (x_e_d, x_e_d_dot)`;
    `reference.acceleration(t_s)` gives x_e_d_ddot and `reference.jerk_and_snap(t_s)` the
    third and fourth derivatives, from the same closed forms."""

    def __init__(self, spec: Trajectory, ee_start_p_world_m, ee_start_euler_zyx_rad):
        self.spec = spec
        self.x0 = np.concatenate([np.asarray(ee_start_p_world_m, float),
                                  np.asarray(ee_start_euler_zyx_rad, float)])
        self._evaluate = {"hover": self._hover, "helix": self._helix,
                          "waypoints": self._waypoints}[spec.type]
        self._pieces = (_min_jerk_pieces(spec) if spec.type == "waypoints"
                        and spec.time_law == "min_jerk" else None)
        if spec.type == "helix":
            # x_e,d - x0 in the basis of the helix: [u; 0], [a x u; 0], [a; 0], [0; turn]
            a = np.asarray(spec.axis_world, float)
            u = np.asarray(spec.start_direction_world, float)
            turn = np.asarray(spec.ee_euler_change_rad, float)
            self._helix_basis = np.zeros((6, 4))
            self._helix_basis[:3, 0], self._helix_basis[:3, 1] = u, np.cross(a, u)
            self._helix_basis[:3, 2], self._helix_basis[3:, 3] = a, turn
        self._last: dict[int, tuple[float, tuple]] = {}  # orders -> (t_s, its evaluation)

    def _at(self, t_s: float, orders: int = 3) -> tuple[np.ndarray, ...]:
        """x_e,d(t_s) and its derivatives up to orders - 1 (3: to the acceleration, 5: to
        the snap, which only some controllers ask for), evaluated once a time: a tick's
        controller and metrics ask for the same t (the public methods hand out copies)."""
        last = self._last.get(orders)
        if last is None or last[0] != t_s:
            last = self._last[orders] = (t_s, self._evaluate(t_s, orders))
        return last[1]

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """x_e,d(t) (6) and its time derivative (6)."""
        x, x_dot = self._at(t_s)[:2]
        return x.copy(), x_dot.copy()

    def acceleration(self, t_s: float) -> np.ndarray:
        """The second time derivative of x_e,d(t) (6)."""
        return self._at(t_s)[2].copy()

    def jerk_and_snap(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The third and fourth time derivatives of x_e,d(t) (6 each). Where the
        trajectory's law steps its acceleration or jerk (the linear law's corners, the
        quintic's ends), the impulses are left out: the derivatives on either side."""
        jerk, snap = self._at(t_s, 5)[3:]
        return jerk.copy(), snap.copy()

    def _hover(self, t_s: float, orders: int):
        return (self.x0.copy(),) + tuple(ZERO6.copy() for _ in range(orders - 1))

    def _helix(self, t_s: float, orders: int):
        """p(s) = p0 + r (cos ws - 1) u + r sin ws (a x u) + rise s a, with a the axis, u the
        start direction (from the axis to the start), w = 2 pi turns; angles e0 + turn s.
        In the basis B = [u, a x u, a, turn]: x - x0 = B c(s), dx/ds = B c'(s),
        d2x/ds2 = B c''(s), c = [r (cos ws - 1), r sin ws, rise s, s], and on to d4x/ds4;
        the time derivatives by the chain rule (Faa di Bruno) with s_dot .. s_dddd."""
        spec = self.spec
        T = spec.move_duration_s
        s, ds1, ds2, ds3, ds4 = time_law(spec.time_law, (t_s - spec.start_s) / T)
        s1, s2 = ds1 / T, ds2 / (T * T)
        r, w = spec.radius_m, 2 * math.pi * spec.turns
        rise = spec.pitch_m_per_turn * spec.turns
        c, sn = math.cos(w * s), math.sin(w * s)
        # c and its derivatives d^n c / ds^n (columns), n = 0..2, and 3, 4 when asked for
        coeffs = [[r * (c - 1), -r * w * sn, -r * w * w * c],
                  [r * sn, r * w * c, -r * w * w * sn],
                  [rise * s, rise, 0.0],
                  [s, 1.0, 0.0]]
        if orders == 5:
            for row, high in zip(coeffs, ([r * w ** 3 * sn, r * w ** 4 * c],
                                          [-r * w ** 3 * c, r * w ** 4 * sn],
                                          [0.0, 0.0], [0.0, 0.0])):
                row += high
        x_s, d1, d2, *high = (self._helix_basis @ np.array(coeffs)).T
        low = (self.x0 + x_s, d1 * s1, d2 * s1 ** 2 + d1 * s2)
        if orders == 3:
            return low
        d3, d4 = high
        s3, s4 = ds3 / T ** 3, ds4 / T ** 4
        return low + (d3 * s1 ** 3 + 3 * d2 * s1 * s2 + d1 * s3,
                      d4 * s1 ** 4 + 6 * d3 * s1 ** 2 * s2 + d2 * (3 * s2 ** 2 + 4 * s1 * s3)
                      + d1 * s4)

    def _waypoints(self, t_s: float, orders: int):
        if self._pieces is not None:
            return self._min_jerk(t_s, orders)
        spec = self.spec
        prev_t, prev = spec.start_s, ZERO6
        for row in spec.waypoints:
            t1, target = row[0], np.asarray(row[1:])
            if t_s < t1:
                T = t1 - prev_t
                s, *ds = time_law(spec.time_law, (t_s - prev_t) / T)
                step = target - prev
                return (self.x0 + prev + step * s,) + tuple(
                    step * d / T ** (n + 1) for n, d in enumerate(ds[:orders - 1]))
            prev_t, prev = t1, target
        return (self.x0 + prev,) + tuple(ZERO6.copy() for _ in range(orders - 1))

    def _min_jerk(self, t_s: float, orders: int):
        for t_first, t_last, piece in self._pieces:
            if t_s < t_last:
                if t_s <= t_first:        # before the piece (the start, or a hold)
                    break
                return (self.x0 + piece(t_s),) + tuple(piece(t_s, n)
                                                      for n in range(1, orders))
        offset = _offset_at(self.spec, t_s)
        return (self.x0 + offset,) + tuple(ZERO6.copy() for _ in range(orders - 1))


def _knots(spec: Trajectory) -> list[tuple[float, np.ndarray]]:
    """(time, offset) of the start (offset zero) and every waypoint."""
    return [(spec.start_s, ZERO6)] + [(row[0], np.asarray(row[1:], float))
                                      for row in spec.waypoints]


def _offset_at(spec: Trajectory, t_s: float) -> np.ndarray:
    """The offset held at t_s outside the moving pieces: the last knot reached."""
    held = ZERO6
    for t, offset in _knots(spec):
        if t <= t_s:
            held = offset
    return held


def _min_jerk_pieces(spec: Trajectory) -> list[tuple[float, float, BSpline]]:
    """The knots cut at every hold (two equal offsets in a row) into runs; each run with
    two or more knots is one clamped quintic spline, at rest at both of its ends."""
    # scipy only here: its import is half a second of every process's start, and only
    # waypoint scenarios with the min-jerk time law need it
    from scipy.interpolate import make_interp_spline

    runs, run = [], []
    for t, offset in _knots(spec):
        if run and np.array_equal(offset, run[-1][1]):
            runs.append(run)
            run = []
        run.append((t, offset))
    runs.append(run)
    rest = [(1, ZERO6), (2, ZERO6)]
    pieces = []
    for run in runs:
        if len(run) < 2:
            continue
        times = np.array([t for t, _ in run])
        offsets = np.array([o for _, o in run])
        spline = make_interp_spline(times, offsets, k=5, bc_type=(rest, rest))
        pieces.append((times[0], times[-1], spline))
    return pieces
