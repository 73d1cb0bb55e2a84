"""Closed-loop inverse kinematics, eq. (16): the top layer.

zeta_r_dot = J_zeta^+ [ T_A(phi_e,r) (x_e,d_dot + K e) - J_sigma sigma_b_dot ],
J^+ = J^T (J J^T)^-1, e = x_e,d - x_e,r, x_e,r the EE pose from zeta_r and the measured
sigma_b; zeta_r integrated at the control rate (forward Euler).
x_e = [p_e (world z-up), phi_e (ZYX Euler)], T_A(phi_e) = blkdiag(I3, T(phi_e)) (eq. 9).
At a kinematic singularity (J_zeta of rank < 6) J_zeta J_zeta^T cannot be inverted:
`step` raises `ClikSingularityError` naming the configuration.
"""

from __future__ import annotations

import numpy as np

from quadarm_iface.frames import euler_rate_map, wrap_angle, zyx_from_rotation
from quadarm_sim.linalg import SingularMatrixError, solve_spd

from .dynamics import SIGMA_COLS, ZETA_COLS, NominalModel, xi_from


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
             sigma_b_dot: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Return (zeta_r, zeta_r_dot) for this tick, then advance zeta_r by one step."""
        xi_r = xi_from(self.zeta_r, sigma_b)
        p_er, R_er, J = self.model.ee_pose_jacobian(xi_r)
        phi_er = zyx_from_rotation(R_er)
        e = np.concatenate([x_d[:3] - p_er, wrap_angle(x_d[3:] - phi_er)])
        self.error = e
        rhs = x_d_dot + self.K * e
        rhs[3:] = euler_rate_map(phi_er) @ rhs[3:]                       # T_A(phi_e,r)
        if sigma_b_dot is not None:
            rhs -= J[:, SIGMA_COLS] @ sigma_b_dot                        # - J_sigma sigma_b_dot
        J_zeta = J[:, ZETA_COLS]
        try:
            y = solve_spd(J_zeta @ J_zeta.T, rhs, "J_zeta J_zeta^T")
        except SingularMatrixError:
            raise ClikSingularityError(_singularity_message(xi_r, J_zeta)) from None
        zeta_r_dot = J_zeta.T @ y                                        # J_zeta^+ (eq. 16)
        zeta_r = self.zeta_r.copy()
        self.zeta_r = zeta_r + self.dt * zeta_r_dot
        return zeta_r, zeta_r_dot
