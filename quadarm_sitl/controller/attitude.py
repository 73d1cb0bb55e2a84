"""Vehicle attitude controller: eqs. (28)-(31).

alpha_theta = k_theta,V (theta_r_dot - theta_dot) + k_theta,P (theta_r - theta)   (28)
alpha_phi   = k_phi,V (phi_r_dot - phi_dot) + k_phi,P (phi_r - phi)               (29)
(with theta_r_dot = phi_r_dot = 0 the printed form; Remark 2's feedforward otherwise)
u_mu = M_pphi^T alpha_p + M_phiphi alpha_phi + M_phiq alpha_q + C_phi xi_dot + g_phi  (30)
mu_b = R_b^T T(phi_b)^-T u_mu = Q(theta, phi)^-T u_mu, Q = R_b^T T (frames.body_rate_map)  (31)
"""

from __future__ import annotations

import numpy as np

from quadarm_iface.frames import body_rate_map
from quadarm_sim.linalg import SingularMatrixError, solve

from .dynamics import PHI


def tilt_accel(kp: float, kv: float, ref: float, ref_dot: float, angle: float,
               rate: float) -> float:
    """eqs. (28), (29)."""
    return kv * (ref_dot - rate) + kp * (ref - angle)


def torque_demand(M: np.ndarray, h: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """eq. (30): u_mu, the generalized force on the Euler-angle coordinates: the rows phi of
    M alpha + h, alpha = [alpha_p, alpha_phi, alpha_q] (11):
    M_pphi^T alpha_p + M_phiphi alpha_phi + M_phiq alpha_q + h_phi."""
    return M[PHI] @ alpha + h[PHI]


def body_torque(u_mu: np.ndarray, euler_zyx_rad) -> np.ndarray:
    """eq. (31): mu_b = R_b^T T(phi_b)^-T u_mu, the inverse of u_mu = T^T R_b mu_b (eq. 13),
    as the solve of Q^T mu_b = u_mu with Q = R_b^T T(phi_b) (the body-frame rate map)."""
    Q = body_rate_map(euler_zyx_rad)
    try:
        return solve(Q.T, u_mu, "T(phi_b)^T R_b")
    except SingularMatrixError:
        raise SingularMatrixError(
            f"eq. (31): T(phi_b)^T is singular at [psi, theta, phi] = "
            f"{np.round(np.asarray(euler_zyx_rad, float), 6).tolist()} rad (theta = +-pi/2: "
            "the singularity of the ZYX Euler angles)") from None
