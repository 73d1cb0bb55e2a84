"""Vehicle position controller: eqs. (20), (21), (23)-(27).

alpha_p   = p_r_ddot + K_p,V (p_r_dot - p_dot) + K_p,P (p_r - p)          (20)
alpha_psi = psi_r_ddot + k_psi,V (psi_r_dot - psi_dot) + k_psi,P (psi_r - psi)  (21)
u_f = M_pp alpha_p + m_pphi^(1) alpha_psi + M_pq alpha_q + C_p xi_dot + g_p  (23)
f_z = ||u_f||, theta_r = atan((u_f,x c psi + u_f,y s psi) / u_f,z),
phi_r = asin((u_f,x s psi - u_f,y c psi) / ||u_f||)                     (24)-(27)
"""

from __future__ import annotations

import math

import numpy as np

from quadarm_iface.frames import wrap_angle

from .dynamics import P


def position_accel(kp: float, kv: float, p_r, p_r_dot, p_r_ddot, p, p_dot) -> np.ndarray:
    """eq. (20)."""
    return p_r_ddot + kv * (p_r_dot - p_dot) + kp * (p_r - p)


def yaw_accel(kp: float, kv: float, psi_r, psi_r_dot, psi_r_ddot, psi, psi_dot) -> float:
    """eq. (21)."""
    return psi_r_ddot + kv * (psi_r_dot - psi_dot) + kp * float(wrap_angle(psi_r - psi))


def force_demand(M: np.ndarray, h: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """eq. (23): u_f, the world-frame force the rotors must produce: the rows p of
    M alpha + h with alpha = [alpha_p, alpha_psi, 0, 0, alpha_q] (11), i.e.
    M_pp alpha_p + m_pphi^(1) alpha_psi + M_pq alpha_q + h_p (the 2nd and 3rd columns of
    M_pphi are the terms (23) leaves out; alpha_theta, alpha_phi are not known yet)."""
    if alpha[4] != 0.0 or alpha[5] != 0.0:
        raise ValueError("eq. (23) takes alpha with alpha_theta = alpha_phi = 0")
    return M[P] @ alpha + h[P]


def thrust_and_tilt(u_f: np.ndarray, psi: float) -> tuple[float, float, float]:
    """eqs. (24)-(27): f_z and the pitch and roll references theta_r, phi_r."""
    f_z = math.hypot(*u_f)
    c, s = math.cos(psi), math.sin(psi)
    theta_r = math.atan2(u_f[0] * c + u_f[1] * s, u_f[2])
    phi_r = math.asin(max(-1.0, min(1.0, (u_f[0] * s - u_f[1] * c) / f_z))) if f_z > 0 else 0.0
    return f_z, theta_r, phi_r
