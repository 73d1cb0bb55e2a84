"""The tilt references' rates from the thrust direction (differential flatness).

Eqs. (25) and (27) make the tilt references functions of the force demand u_f (world) and
the yaw psi:
  theta_r = atan2(a, u_z),   a = u_x cos psi + u_y sin psi                      (25)
  phi_r   = asin(w / ||u_f||), w = u_x sin psi - u_y cos psi                     (27)
so their first and second time derivatives follow exactly, by the chain rule, from
u_f_dot, u_f_ddot, psi_dot and psi_ddot. Along the reference the force demand is
u_f = m (p_ddot + g e_z) + (the arm's terms), so u_f_dot and u_f_ddot come from the
reference's jerk and snap: the attitude loop (28), (29) is then given the rate and the
acceleration of its reference (the paper's Remark 2, done exactly) instead of a filtered
difference of theta_r.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class TiltRates(NamedTuple):
    theta_dot: float
    theta_ddot: float
    phi_dot: float
    phi_ddot: float


def tilt_reference_rates(u_f, u_f_dot, u_f_ddot, psi: float, psi_dot: float,
                         psi_ddot: float) -> TiltRates:
    """d/dt and d2/dt2 of (25) and (27) given the derivatives of u_f and psi."""
    ux, uy, uz = u_f
    dux, duy, duz = u_f_dot
    ddux, dduy, dduz = u_f_ddot
    c, s = math.cos(psi), math.sin(psi)
    # a = u_x c + u_y s and w = u_x s - u_y c: u_f's horizontal part in the yawed frame
    a, w = ux * c + uy * s, ux * s - uy * c
    da = dux * c + duy * s - psi_dot * w
    dw = dux * s - duy * c + psi_dot * a
    dda = ddux * c + dduy * s - 2 * psi_dot * dw + psi_dot ** 2 * a - psi_ddot * w
    ddw = ddux * s - dduy * c + 2 * psi_dot * da + psi_dot ** 2 * w + psi_ddot * a
    # (25): theta = atan2(a, b), b = u_z
    b, db, ddb = uz, duz, dduz
    q = a * a + b * b
    num = b * da - a * db
    theta_dot = num / q
    theta_ddot = (b * dda - a * ddb) / q - num * 2 * (a * da + b * db) / q ** 2
    # (27): phi = asin(r), r = w / n, n = ||u_f||
    u, du, ddu = (np.asarray(v, float) for v in (u_f, u_f_dot, u_f_ddot))
    n = math.sqrt(u @ u)
    dn = (u @ du) / n
    ddn = (du @ du + u @ ddu) / n - (u @ du) ** 2 / n ** 3
    r = w / n
    dr = dw / n - w * dn / n ** 2
    ddr = ddw / n - 2 * dw * dn / n ** 2 - w * ddn / n ** 2 + 2 * w * dn ** 2 / n ** 3
    k = 1.0 / math.sqrt(max(1e-12, 1.0 - r * r))
    phi_dot = dr * k
    phi_ddot = ddr * k + r * dr * dr * k ** 3
    return TiltRates(theta_dot, theta_ddot, phi_dot, phi_ddot)
