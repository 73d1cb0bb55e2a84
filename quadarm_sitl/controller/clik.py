"""Closed-loop inverse kinematics, eq. (16): the top layer.

zeta_r_dot = J_zeta^+ [ T_A(phi_e,r) (x_e,d_dot + K e) - J_sigma sigma_b_dot ],
J^+ = J^T (J J^T)^-1, e = x_e,d - x_e,r, x_e,r the EE pose from zeta_r and the measured
sigma_b; zeta_r integrated at the control rate (forward Euler).
x_e = [p_e (world z-up), phi_e (ZYX Euler)], T_A(phi_e) = blkdiag(I3, T(phi_e)) (eq. 9).
At a kinematic singularity (J_zeta of rank < 6) J_zeta J_zeta^T cannot be inverted:
`step` raises `ClikSingularityError` naming the configuration.

The reference accelerations, exactly (the paper's Remark 1 without a filter): (16) is
J_zeta zeta_r_dot = b with b = T_A (x_e,d_dot + K e) - J_sigma sigma_b_dot; its time
derivative along the CLIK's own motion (xi_r_dot = [zeta_r_dot, sigma_b_dot]) is

  zeta_r_ddot = J_zeta^+ (b_dot - J_zeta_dot zeta_r_dot)
                + (I - J_zeta^+ J_zeta) J_zeta_dot^T (J_zeta J_zeta^T)^-1 b       (16')
  b_dot = T_A_dot (x_e,d_dot + K e) + T_A (x_e,d_ddot + K e_dot) - J_sigma_dot sigma_b_dot
  e_dot = x_e,d_dot - x_e,r_dot,  [p_e,r_dot; T(phi_e,r) phi_e,r_dot] = J xi_r_dot

(the derivative of the pseudo-inverse of a full-row-rank J: Golub and Pereyra, SIAM J.
Numer. Anal. 10, 1973), less J_sigma sigma_b_ddot when sigma_b_ddot is known. J_dot is the Jacobian's rate along
xi_r_dot, by a central difference of J over +-H_S seconds of that motion (Pinocchio's
getFrameJacobianTimeVariation does not give d/dt J for the xi model's composite root
joint: tests/test_model_numerics.py).
"""

from __future__ import annotations

import numpy as np

from quadarm_iface.frames import euler_rate_map, euler_rate_map_dot, wrap_angle, zyx_from_rotation
from quadarm_sim.linalg import SingularMatrixError, solve_spd

from .dynamics import SIGMA_COLS, ZETA_COLS, NominalModel, xi_from


H_S = 1e-6   # the step of J_dot's central difference (s of the CLIK's motion)


class ClikSingularityError(SingularMatrixError):
    """The CLIK (16) met a singular J_zeta J_zeta^T; the message gives the configuration."""


def _singularity_message(xi: np.ndarray, J_zeta: np.ndarray) -> str:
    fmt = lambda v: "[" + ", ".join(f"{x:.6g}" for x in v) + "]"            # noqa: E731
    return (f"CLIK (eq. 16): J_zeta J_zeta^T is singular (J_zeta of rank "
            f"{np.linalg.matrix_rank(J_zeta)} < 6: a kinematic singularity, the vehicle's "
            f"position and yaw and the arm cannot move the EE in every direction) at "
            f"p_b = {fmt(xi[0:3])} m, [psi, theta, phi] = {fmt(xi[3:6])} rad, "
            f"q = {fmt(xi[6:])} rad")


class Clik:
    def __init__(self, model: NominalModel, gain: float, dt_s: float):
        self.model = model
        self.K = gain                  # K = gain * I6
        self.dt = dt_s
        self.zeta_r = None
        self.error = np.zeros(6)       # e of eq. (16): [position (m), ZYX angles (rad)]
        self.jacobian = None           # J of the last step, at its xi_r

    def reset(self, zeta: np.ndarray, x_d: np.ndarray, sigma_b: np.ndarray,
              iterations: int = 500) -> None:
        """Start from the measured zeta and run (16) at rest (x_d_dot = 0, sigma_b fixed)
        until x_e,r meets x_d: the run then starts with e ~ 0 and no jump in zeta_r_dot."""
        self.zeta_r = np.asarray(zeta, float).copy()
        for _ in range(iterations):
            self.step(x_d, np.zeros(6), sigma_b, None)
            if np.linalg.norm(self.error) < 1e-12:
                break

    def step(self, x_d: np.ndarray, x_d_dot: np.ndarray, sigma_b: np.ndarray,
             sigma_b_dot: np.ndarray | None, *, x_d_ddot: np.ndarray | None = None,
             sigma_b_motion: np.ndarray | None = None,
             sigma_b_accel: np.ndarray | None = None):
        """Return (zeta_r, zeta_r_dot, zeta_r_ddot) for this tick, then advance zeta_r by
        one step. `sigma_b_dot`: the J_sigma sigma_b_dot term of (16) (None: left out).
        zeta_r_ddot (16') when `x_d_ddot` is given (else None), with sigma_b moving at
        `sigma_b_motion` (None: at rest) and accelerating at `sigma_b_accel` (None: 0)."""
        xi_r = xi_from(self.zeta_r, sigma_b)
        p_er, R_er, J = self.model.ee_pose_jacobian(xi_r)
        self.jacobian = J               # at this tick's xi_r, for the arm's tilt correction
        phi_er = zyx_from_rotation(R_er)
        e = np.concatenate([x_d[:3] - p_er, wrap_angle(x_d[3:] - phi_er)])
        self.error = e
        T_er = euler_rate_map(phi_er)
        v_d = x_d_dot + self.K * e
        rhs = v_d.copy()
        rhs[3:] = T_er @ v_d[3:]                                         # T_A(phi_e,r)
        if sigma_b_dot is not None:
            rhs -= J[:, SIGMA_COLS] @ sigma_b_dot                        # - J_sigma sigma_b_dot
        J_zeta = J[:, ZETA_COLS]
        try:
            JJt = J_zeta @ J_zeta.T
            y = solve_spd(JJt, rhs, "J_zeta J_zeta^T")
        except SingularMatrixError:
            raise ClikSingularityError(_singularity_message(xi_r, J_zeta)) from None
        zeta_r_dot = J_zeta.T @ y                                        # J_zeta^+ (eq. 16)
        zeta_r_ddot = None
        if x_d_ddot is not None:
            sigma_dot = np.zeros(2) if sigma_b_motion is None else np.asarray(sigma_b_motion)
            zeta_r_ddot = self._acceleration(xi_r, J, JJt, y, zeta_r_dot, phi_er, T_er, v_d,
                                             x_d_dot, x_d_ddot, sigma_b_dot, sigma_dot,
                                             sigma_b_accel)
        zeta_r = self.zeta_r.copy()
        self.zeta_r = zeta_r + self.dt * zeta_r_dot
        return zeta_r, zeta_r_dot, zeta_r_ddot

    def _acceleration(self, xi_r, J, JJt, y, zeta_r_dot, phi_er, T_er, v_d, x_d_dot,
                      x_d_ddot, sigma_b_dot, sigma_dot, sigma_ddot) -> np.ndarray:
        """eq. (16'), the time derivative of (16) (see the module's docstring)."""
        xi_r_dot = xi_from(zeta_r_dot, sigma_dot)
        J_dot = (self.model.ee_jacobian(xi_r + H_S * xi_r_dot)
                 - self.model.ee_jacobian(xi_r - H_S * xi_r_dot)) / (2 * H_S)
        twist = J @ xi_r_dot                                             # [p_e,r_dot; omega]
        phi_er_dot = np.linalg.solve(T_er, twist[3:])
        # e's rate over the forward-Euler step that integrates (16): the continuous -K e
        # plus the step's own (dt / 2) x_e,d_ddot (x_e,d moves on its curve, x_e,r on the
        # step's straight line; 10 % of x_e,d_ddot at K dt = 0.2)
        e_dot = (x_d_dot - np.concatenate([twist[:3], phi_er_dot])
                 + 0.5 * self.dt * x_d_ddot)
        a_d = x_d_ddot + self.K * e_dot
        b_dot = np.concatenate([a_d[:3], T_er @ a_d[3:]
                                + euler_rate_map_dot(phi_er, phi_er_dot) @ v_d[3:]])
        if sigma_b_dot is not None:
            b_dot -= J_dot[:, SIGMA_COLS] @ sigma_b_dot
            if sigma_ddot is not None:
                b_dot -= J[:, SIGMA_COLS] @ sigma_ddot
        J_zeta, J_zeta_dot = J[:, ZETA_COLS], J_dot[:, ZETA_COLS]
        row = J_zeta.T @ solve_spd(JJt, b_dot - J_zeta_dot @ zeta_r_dot, "J_zeta J_zeta^T")
        w = J_zeta_dot.T @ y                                             # J_zeta_dot^T lambda
        null = w - J_zeta.T @ solve_spd(JJt, J_zeta @ w, "J_zeta J_zeta^T")
        return row + null
