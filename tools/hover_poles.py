#!/usr/bin/env python3
"""Closed-loop poles of the hover pitch (and roll) cascade for each gain profile.

Hover linearisation of eqs. (20), (24)-(27) and (28) with exact inverse dynamics:
x'' = g theta, theta_r = alpha_x / g, alpha_x = -Kp,V x' - Kp,P x,
theta'' = -k_V theta' + k_P (theta_r - theta)  =>
s^4 + k_V s^3 + k_P s^2 + k_P Kp,V s + k_P Kp,P = 0.
With Remark 2's feedforward (theta'' = k_V (theta_r_dot_f - theta') + k_P (theta_r - theta),
theta_r_dot_f = s / (tau s + 1) theta_r) the polynomial becomes
s^2 (tau s + 1)(s^2 + k_V s + k_P) + (k_V s + k_P (tau s + 1))(Kp,V s + Kp,P) = 0.
Continuous time, no sensor sampling or filters: a first look, not the last word.
Usage: python tools/hover_poles.py [gains.toml]
"""

import sys

import numpy as np

from quadarm_sitl.config import BUILTIN
from quadarm_sim.tomlcheck import load_toml


def poles(kp_att: float, kv_att: float, kp_pos: float, kv_pos: float,
          ff_tau: float = 0.0) -> np.ndarray:
    P = np.polynomial.polynomial
    if ff_tau <= 0:
        return np.roots([1.0, kv_att, kp_att, kp_att * kv_pos, kp_att * kp_pos])
    lhs = P.polymul(P.polymul([0, 0, 1], [1, ff_tau]), [kp_att, kv_att, 1])
    rhs = P.polymul([kp_att, kv_att + kp_att * ff_tau], [kp_pos, kv_pos])
    return np.roots(P.polyadd(lhs, rhs)[::-1])


def main() -> None:
    profiles = load_toml(sys.argv[1] if len(sys.argv) > 1 else BUILTIN["gains"])
    for name, g in profiles.items():
        for axis in ("pitch", "roll"):
            r = poles(g[f"{axis}_kp"], g[f"{axis}_kv"], g["position_kp"], g["position_kv"],
                      g["attitude_feedforward_tau_s"])
            verdict = "UNSTABLE" if np.any(r.real > 0) else "stable"
            roots = ", ".join(f"{z.real:+.2f}{z.imag:+.2f}j" for z in r)
            print(f"{name:8s} {axis:5s}: {verdict:8s} poles {roots}")


if __name__ == "__main__":
    main()
