#!/usr/bin/env python3
"""What each term of a profile buys: the profile flown whole, then with each term off in
turn (what `default` does in its place), in process, paper task, paper conditions.

Prints a markdown table: for each variant, over the seeds, the worst EE error peak and
last-5-s mean (position, orientation) and the rotor range.

Usage: python tools/ablation.py [--gains lagfree] [--seeds 101 102 103 104 105]
"""

from __future__ import annotations

import argparse
import dataclasses

from quadarm_sitl.config import load_run_config
from quadarm_sitl.flight.inproc import run_inproc

# term -> (what it is, the gains that turn it off: what `default` has in its place)
TERMS = {
    "clik_exact_accel": ("reference accelerations from (16') (off: s/(0.02 s + 1))",
                         {"clik_exact_accel": False, "reference_accel_tau_s": 0.02}),
    "tilt_flatness": ("tilt reference rate and acceleration from jerk and snap "
                      "(off: s/(0.2 s + 1) of theta_r, phi_r)",
                      {"tilt_flatness": False, "attitude_feedforward_tau_s": 0.2}),
    "flatness_vehicle_path": ("the vehicle's planned path's jerk and snap in the tilt's "
                              "flatness (off: the EE's)", {"flatness_vehicle_path": False}),
    "pose_observer": ("pose observer (off: first-order filter, 0.03 s, per sample)",
                      {"pose_observer": False, "velocity_filter_tau_s": 0.03,
                       "velocity_filter_per_sample": True}),
    "translation_adaptation_rate": ("translational inertia's scale adapted (off: nominal)",
                                    {"translation_adaptation_rate": 0.0}),
    "position_ki": ("integral action on position (off: none)", {"position_ki": 0.0}),
    "clik_planned_tilt": ("the CLIK on the planned tilt (off: the measured one through "
                          "the same filter)", {"clik_planned_tilt": False}),
    "arm_tilt_correction": ("the arm takes up the tilt the CLIK's filter lags (off: none)",
                            {"arm_tilt_correction": False}),
}
# terms a profile may leave off: turned on in turn
EXTRA = {
    "tilt_coupling": ("the tilt columns of M_pphi in (23), fed forward", {"tilt_coupling": True}),
}


def worst(summaries: list[dict]) -> list[str]:
    if not all(s["stable"] for s in summaries):
        n = sum(not s["stable"] for s in summaries)
        return [f"{n} of {len(summaries)} diverge"] + [""] * 4
    m = lambda key: max(s[key] for s in summaries)                  # noqa: E731
    return [f"{m('ee_pos_err_max_m') * 1e3:.1f} mm / {m('ee_rot_err_max_rad') * 1e3:.1f} mrad",
            f"{m('ee_pos_err_final_m') * 1e3:.2f} mm / {m('ee_rot_err_final_rad') * 1e3:.2f} mrad",
            f"{min(s['rotor_thrust_min_n'] for s in summaries):.1f} .. "
            f"{m('rotor_thrust_max_n'):.1f} N"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", default="lagfree")
    ap.add_argument("--seeds", type=int, nargs="+", default=[101, 102, 103, 104, 105])
    args = ap.parse_args()
    cfg = load_run_config(overrides={"gains": args.gains})
    variants = [("all terms", {})] + [
        (f"without: {what}", off) for name, (what, off) in TERMS.items()
        if getattr(cfg.gains, name) not in (False, 0.0)] + [
        (f"with: {what}", on) for name, (what, on) in EXTRA.items()
        if not getattr(cfg.gains, name)]
    print(f"`{args.gains}`, seeds {', '.join(map(str, args.seeds))} (worst over the seeds)\n")
    print("| variant | EE error peak | EE error, last 5 s | rotors |")
    print("| --- | --- | --- | --- |")
    for label, off in variants:
        gains = dataclasses.replace(cfg.gains, **off)
        flights = [run_inproc(dataclasses.replace(cfg, gains=gains, seed=seed))
                   for seed in args.seeds]
        print("| " + " | ".join([label] + worst(flights)[:3]) + " |", flush=True)


if __name__ == "__main__":
    main()
