"""Manipulator controller: eqs. (19) and (33).

alpha_q = q_r_ddot + K_q,V (q_r_dot - q_dot) + K_q,P (q_r - q)                    (19)
tau = M_pq^T alpha_p + M_phiq^T alpha_phi + M_qq alpha_q + C_q xi_dot + g_q      (33)
"""

from __future__ import annotations

import numpy as np

from .dynamics import Q


def joint_accel(kp: float, kv: float, q_r, q_r_dot, q_r_ddot, q, q_dot) -> np.ndarray:
    """eq. (19)."""
    return q_r_ddot + kv * (q_r_dot - q_dot) + kp * (q_r - q)


def joint_torque(M: np.ndarray, h: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """eq. (33), the rows q of M alpha + h, alpha = [alpha_p, alpha_phi, alpha_q] (11):
    M_pq^T alpha_p + M_phiq^T alpha_phi + M_qq alpha_q + h_q."""
    return M[Q] @ alpha + h[Q]
