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

Delay margin: the same loop with every measurement delayed by T and the velocities taken
through the first-order filter s / (tau_v s + 1): 1 + exp(-s T) L(s) = 0 with
L = (k_V D + k_P) / s^2 + (k_V F + k_P)(Kp,V D + Kp,P) / s^4, D = s / (tau_v s + 1),
F = s / (tau s + 1) (0 without feedforward). The margin is the smallest T that puts a root
on the imaginary axis. The flown margin is smaller (25 Hz hold, noise, the arm): compare
the profiles by it, and fly them (docs/gains.md) for the figure that counts.
With a motor lag 1 / (tau_m s + 1) on the torque (the Pelican's rotors: tau_m 12.5 ms up,
25 ms down; the slower one is taken) the loop is L / (tau_m s + 1) and the polynomial
gains the factor (tau_m s + 1) on its s^4 (tau s + 1) term; a profile with
rotor_lag_lead = true leads the lag away (tau_m s + 1 in front of it), so its loop is the
lag-free one, less the one tick of the backward difference the lead takes.
With integral action on position (position_ki: alpha_x = -Kp,V x' - Kp,P x - Kp,I int x)
the position factor is (Kp,V s^2 + Kp,P s + Kp,I) and the rest is multiplied by s. A profile
with the pose observer takes its velocities without the first-order filter (D = s: the
observer's own dynamics are left out, as the sampling is), and one with tilt_flatness
feeds the tilt references' rates forward from the reference alone (F = 0: nothing of it
is in the loop).
Usage: python tools/hover_poles.py [gains.toml] [--motor-lag-s 0.025]
"""

import sys

import numpy as np

from quadarm_sitl.config import BUILTIN
from quadarm_sim.tomlcheck import load_toml


def poles(kp_att: float, kv_att: float, kp_pos: float, kv_pos: float,
          ff_tau: float = 0.0, lag_s: float = 0.0, ki_pos: float = 0.0) -> np.ndarray:
    """Roots of s^4 (tau s + 1)(tau_m s + 1) + (k_V s + k_P) s^2 (tau s + 1)
    + (k_V s [ff] + k_P (tau s + 1)) (Kp,V s + Kp,P); without feedforward tau = 0 and the
    k_V s [ff] term is 0 (the polynomials of the module docstring); with Kp,I all of it
    times s, the position factor Kp,V s^2 + Kp,P s + Kp,I."""
    P = np.polynomial.polynomial
    ff = [1.0, ff_tau] if ff_tau > 0 else [1.0]
    lhs = P.polymul(P.polymul([0, 0, 0, 0, 1], ff), [1.0, lag_s])
    lhs = P.polyadd(lhs, P.polymul(P.polymul([0, 0, kp_att, kv_att], [1.0]), ff))
    outer = ([kp_att, kv_att + kp_att * ff_tau] if ff_tau > 0 else [kp_att])
    position = [kp_pos, kv_pos]
    if ki_pos > 0:
        lhs, position = P.polymul(lhs, [0, 1]), [ki_pos, kp_pos, kv_pos]
    rhs = P.polymul(outer, position)
    return np.roots(P.polyadd(lhs, rhs)[::-1])       # np.roots drops leading zeros


def delay_margin_s(kp_att: float, kv_att: float, kp_pos: float, kv_pos: float,
                   ff_tau: float, vel_tau: float, lag_s: float = 0.0,
                   ki_pos: float = 0.0) -> float:
    w = np.logspace(-2, 3, 200_000)
    s = 1j * w
    D = s / (vel_tau * s + 1)
    F = s / (ff_tau * s + 1) if ff_tau > 0 else 0.0 * s
    L = (kv_att * D + kp_att) / s**2 + (kv_att * F + kp_att) * (kv_pos * D + kp_pos
                                                                + ki_pos / s) / s**4
    L = L / (lag_s * s + 1)
    crossings = np.nonzero(np.diff(np.sign(np.abs(L) - 1.0)))[0]
    if crossings.size == 0:
        return float("inf")
    return float(min((np.pi + np.angle(L[i])) % (2 * np.pi) / w[i] for i in crossings))


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    lag_s = 0.0
    if "--motor-lag-s" in sys.argv:
        lag_s = float(sys.argv[sys.argv.index("--motor-lag-s") + 1])
        args = [a for a in args if a != str(sys.argv[sys.argv.index("--motor-lag-s") + 1])]
    profiles = load_toml(args[0] if args else BUILTIN["gains"])
    if lag_s:
        print(f"with a motor lag of {lag_s * 1e3:g} ms (led away where rotor_lag_lead = true)")
    for name, g in profiles.items():
        lag = 0.0 if g.get("rotor_lag_lead") else lag_s
        ff_tau = 0.0 if g.get("tilt_flatness") else g["attitude_feedforward_tau_s"]
        vel_tau = 0.0 if g.get("pose_observer") else g["velocity_filter_tau_s"]
        ki = g.get("position_ki", 0.0)
        for axis in ("pitch", "roll"):
            r = poles(g[f"{axis}_kp"], g[f"{axis}_kv"], g["position_kp"], g["position_kv"],
                      ff_tau, lag, ki)
            verdict = "UNSTABLE" if np.any(r.real > 0) else "stable"
            roots = ", ".join(f"{z.real:+.2f}{z.imag:+.2f}j" for z in r)
            margin = "" if verdict == "UNSTABLE" else "  delay margin %.0f ms" % (1e3 * (
                delay_margin_s(g[f"{axis}_kp"], g[f"{axis}_kv"], g["position_kp"],
                               g["position_kv"], ff_tau, vel_tau, lag, ki)))
            print(f"{name:14s} {axis:5s}: {verdict:8s} poles {roots}{margin}")


if __name__ == "__main__":
    main()
