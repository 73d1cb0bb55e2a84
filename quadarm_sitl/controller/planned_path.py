"""The vehicle's planned path: its reference's jerk and snap, for the tilt's flatness.

The attitude references' rates (flatness.py, Remark 2 done exactly) need u_f_dot and
u_f_ddot along the reference. The rotors' force moves the whole vehicle-arm system,
u_f = m (p_ddot + g e_z) + (the arm's terms) with p the vehicle's position, so those are
m times the jerk and the snap of the vehicle's reference path p_r, not of the EE's: with
the arm holding the EE's orientation while the vehicle tilts, the vehicle flies a path of
its own (on the paper's helix its jerk is 3-4 % below the EE's), and a tilt rate fed
forward from the EE's path leaves the attitude loop 1-2 mrad behind, which the soft
position loop turns into up to 10 mm of EE error (noise-free, exact model).

p_r comes from the CLIK (16): its zeta_r_ddot (16') is the reference's acceleration, but
the CLIK the loops fly runs on the measured tilt's deviation too, so its derivatives carry
the sensors' noise and close a loop through the attitude. The planned path is a second
CLIK (16), (16') of the same gain, run on the planned tilt alone (the tilt the EE
reference's acceleration needs, (25), (27), with its rates from flatness): a function of
time only. What it adds to the EE's jerk and snap (the trajectory's, exact) is the rate
and the acceleration of

  d = p_r_ddot - p_e,d_ddot          (the vehicle's planned acceleration less the EE's)

taken through a critically damped second-order filter of bandwidth omega (its state
[d_f, d_f_dot], and d_f_ddot = omega^2 (d - d_f) - 2 omega d_f_dot):

  p_r_dddot = p_e,d_dddot + d_f_dot,   p_r_ddddot = p_e,d_ddddot + d_f_ddot

d is smooth along the path but steps where the time law's jerk does (the CLIK's tilt rate
steps with it, at the move's start and end): the filter turns those steps into bounded
bumps. Its delay (2 / omega, 0.4 s) is taken back by running the planned path that far
ahead: it depends on time alone, so the filter's output at t + 2 / omega stands for d at t
(at the helix's fastest turn, 1 rad/s, the phase left is 0.005 rad).
"""

from __future__ import annotations

import numpy as np

from .clik import Clik
from .flatness import tilt_reference_rates
from .position import thrust_and_tilt

BANDWIDTH_RAD_S = 5.0      # omega: passes the helix's <= 1 rad/s (96 %), bounds the steps
                           # at the time law's ends (at 20 rad/s they reach the rotors:
                           # short_hop's thrust spans -69 .. 79 N, at 5 rad/s -6.7 .. 21.7 N)


def planned_tilt(reference, gravity_m_s2: float, t_s: float, psi: float, psi_dot: float,
                 psi_ddot: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sigma_p = [theta_p, phi_p] of (25), (27) for the EE reference's acceleration
    and the yaw psi, and its first two rates from the reference's jerk and snap
    (flatness.py)."""
    a = reference.acceleration(t_s)[:3] + np.array([0.0, 0.0, gravity_m_s2])
    jerk, snap = reference.jerk_and_snap(t_s)
    _f, theta_p, phi_p = thrust_and_tilt(a, psi)                              # (24)-(27)
    tr = tilt_reference_rates(a, jerk[:3], snap[:3], psi, psi_dot, psi_ddot)
    return (np.array([theta_p, phi_p]), np.array([tr.theta_dot, tr.phi_dot]),
            np.array([tr.theta_ddot, tr.phi_ddot]))


class PlannedVehiclePath:
    def __init__(self, clik: Clik, reference, gravity_m_s2: float,
                 bandwidth_rad_s: float = BANDWIDTH_RAD_S):
        """`reference` and `gravity_m_s2`: the EE reference and the gravity the planned
        tilt is taken from (`planned_tilt`), as the flown CLIK's."""
        # scipy only here: its import is half a second of a process's start, and only the
        # profiles that plan the vehicle's path need it
        from scipy.linalg import expm
        self.clik, self.reference, self.gravity_m_s2 = clik, reference, gravity_m_s2
        self.dt = dt = clik.dt
        w = self.omega = bandwidth_rad_s
        # the filter d_f'' = w^2 (d - d_f) - 2 w d_f', held d over a tick (zero-order hold)
        A = np.array([[0.0, 1.0], [-w * w, -2.0 * w]])
        B = np.array([[0.0], [w * w]])
        Phi = expm(np.block([[A, B], [np.zeros((1, 3))]]) * dt)
        self._Ad, self._Bd = Phi[:2, :2], Phi[:2, 2]
        self.lead_ticks = round(2.0 / (w * dt))         # the filter's delay, in ticks
        self._state = np.zeros((2, 3))                  # [d_f, d_f_dot], per axis
        self._d = np.zeros(3)
        self._psi_rates = (0.0, 0.0)
        self._t = 0.0                                   # where the planned path is

    def start(self, zeta: np.ndarray, t_s: float) -> None:
        """At the flight's first tick: from the measured zeta, at rest on the plan (as the
        flown CLIK starts). The lead is taken up over the first ticks, two steps of the
        planned path a tick, not at once: the first answer must not wait for a hundred
        CLIK steps (in real time it would come late), and the reference barely moves in
        the lead's first 0.4 s (a time law starts at rest)."""
        x_d, _ = self.reference(t_s)
        sigma, _, _ = planned_tilt(self.reference, self.gravity_m_s2, t_s, zeta[3], 0.0, 0.0)
        self.clik.reset(zeta, x_d, sigma)
        self._t = t_s

    def _step(self) -> None:
        """One step of the planned CLIK (16), (16') and of the filter of d."""
        t = self._t
        x_d, x_d_dot = self.reference(t)
        x_d_ddot = self.reference.acceleration(t)
        sigma, sigma_dot, sigma_ddot = planned_tilt(self.reference, self.gravity_m_s2, t,
                                                    self.clik.zeta_r[3], *self._psi_rates)
        _zeta, zeta_dot, zeta_ddot = self.clik.step(
            x_d, x_d_dot, sigma, None, x_d_ddot=x_d_ddot,
            sigma_b_motion=sigma_dot, sigma_b_accel=sigma_ddot)              # (16), (16')
        self._psi_rates = (zeta_dot[3], zeta_ddot[3])
        self._d = zeta_ddot[:3] - x_d_ddot[:3]
        self._state = self._Ad @ self._state + np.outer(self._Bd, self._d)
        self._t = t + self.dt

    def jerk_and_snap(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """p_r_dddot and p_r_ddddot (world z-up) at this tick t_s (the path as it stands:
        `advance` moves it)."""
        jerk, snap = (v[:3] for v in self.reference.jerk_and_snap(t_s))
        d_f, d_f_dot = self._state
        d_f_ddot = self.omega ** 2 * (self._d - d_f) - 2.0 * self.omega * d_f_dot
        return jerk + d_f_dot, snap + d_f_ddot

    def advance(self, t_s: float) -> None:
        """The planned path one tick on, once a control tick t_s after its jerk and snap
        are read: one step of the planned CLIK and its filter, two while the lead is
        still being taken up."""
        self._step()
        if self._t < t_s + (self.lead_ticks + 0.5) * self.dt:
            self._step()
