"""Vehicle attitude controller: eqs. (28)-(31).

alpha_theta = k_theta,V (theta_r_dot - theta_dot) + k_theta,P (theta_r - theta)   (28)
alpha_phi   = k_phi,V (phi_r_dot - phi_dot) + k_phi,P (phi_r - phi)               (29)
(with theta_r_dot = phi_r_dot = 0 the printed form; Remark 2's feedforward otherwise)
u_mu = M_pphi^T alpha_p + M_phiphi alpha_phi + M_phiq alpha_q + C_phi xi_dot + g_phi  (30)
mu_b = R_b^T T(phi_b)^-T u_mu = Q(theta, phi)^-T u_mu, Q = R_b^T T (frames.body_rate_map)  (31)

Compiled (quadarm_sim.compiled): `rotation_layer` is one tick's (28)-(31) and the arm's
(33) in one call.
"""

from __future__ import annotations

import math

import numpy as np

from quadarm_iface import frames
from quadarm_sim.linalg import SingularMatrixError

from quadarm_sim.compiled import jit

from .arm import joint_torque
from .dynamics import mass_matrix_norms

body_rate_map = jit(frames.body_rate_map)
# |cos theta| below this: Q (det Q = -cos theta) is singular to working precision
VERTICAL_COS = 1e-12


@jit
def tilt_accel(kp: float, kv: float, ref: float, ref_dot: float, angle: float,
               rate: float) -> float:
    """eqs. (28), (29)."""
    return kv * (ref_dot - rate) + kp * (ref - angle)


@jit
def torque_demand(M: np.ndarray, h: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """eq. (30): u_mu, the generalized force on the Euler-angle coordinates: the rows phi of
    M alpha + h, alpha = [alpha_p, alpha_phi, alpha_q] (11):
    M_pphi^T alpha_p + M_phiphi alpha_phi + M_phiq alpha_q + h_phi."""
    return M[3:6] @ alpha + h[3:6]


@jit
def _body_torque(u_mu: np.ndarray, euler_zyx_rad: np.ndarray) -> np.ndarray:
    """eq. (31) as the solve of Q^T mu_b = u_mu, Q = R_b^T T(phi_b) (the body-frame rate
    map); Q is regular away from theta = +-pi/2 (`check_attitude`)."""
    return np.linalg.solve(body_rate_map(euler_zyx_rad).T, u_mu)


def check_attitude(euler_zyx_rad) -> None:
    """SingularMatrixError at the singularity of eq. (31) (theta = +-pi/2)."""
    if abs(math.cos(euler_zyx_rad[1])) < VERTICAL_COS:
        raise SingularMatrixError(
            f"eq. (31): T(phi_b)^T is singular at [psi, theta, phi] = "
            f"{np.round(np.asarray(euler_zyx_rad, float), 6).tolist()} rad (theta = +-pi/2: "
            "the singularity of the ZYX Euler angles)")


def body_torque(u_mu: np.ndarray, euler_zyx_rad) -> np.ndarray:
    """eq. (31): mu_b = R_b^T T(phi_b)^-T u_mu, the inverse of u_mu = T^T R_b mu_b (eq. 13)."""
    check_attitude(euler_zyx_rad)
    return _body_torque(np.asarray(u_mu, float), np.asarray(euler_zyx_rad, float))


@jit
def rotation_layer(pitch_kp, pitch_kv, roll_kp, roll_kv, theta_r, phi_r, tilt_ref_rate,
                   xi, xi_dot, M, h, alpha):
    """One tick of (28)-(31) and (33) at the measured xi, xi_dot with the nominal M, h and
    alpha from (19)-(21) (`position.translation_layer`): alpha completed with the tilt
    accelerations, mu_b, tau, and the norms of Fig. 10. The attitude must have passed
    `check_attitude`."""
    alpha = alpha.copy()
    alpha[4] = tilt_accel(pitch_kp, pitch_kv, theta_r, tilt_ref_rate[0],
                          xi[4], xi_dot[4])                                      # (28)
    alpha[5] = tilt_accel(roll_kp, roll_kv, phi_r, tilt_ref_rate[1], xi[5], xi_dot[5])  # (29)
    u_mu = torque_demand(M, h, alpha)                                            # (30)
    mu_b = _body_torque(u_mu, xi[3:6])                                           # (31)
    tau = joint_torque(M, h, alpha)                                              # (33)
    M_norm, M0_norm = mass_matrix_norms(M)                                       # Fig. 10
    return alpha, mu_b, tau, M_norm, M0_norm
