#!/usr/bin/env python3
"""Every built-in scenario on each built-in vehicle over several seeds, in process: the
table of docs/gains.md (EE errors, rotor range, time saturated).

Usage: python tools/scenario_table.py [--vehicles paper pelican] [--seeds 1 2 3 4 5]
           [--scenarios NAME ...] [--gains PROFILE] [--conditions paper]
Each vehicle flies its own gain profile (paper: default, pelican: pelican) unless --gains.
"""

import argparse
import multiprocessing

import numpy as np

from quadarm_sitl.commands.loading import vehicle_overrides
from quadarm_sitl.config import load_run_config
from quadarm_sitl.config.files import BUILTIN_SCENARIOS
from quadarm_sitl.flight.inproc import run_inproc


def fly(job: tuple) -> dict:
    vehicle, scenario, seed, gains, conditions = job
    cfg = load_run_config(overrides={**vehicle_overrides(vehicle, gains),
                                     "scenario": f"builtin:{scenario}", "seed": seed,
                                     "conditions": conditions})
    s = run_inproc(cfg)
    return {"vehicle": vehicle, "scenario": scenario, "seed": seed, **{k: s.get(k) for k in (
        "stable", "ee_pos_err_max_m", "ee_rot_err_max_rad", "ee_pos_err_final_m",
        "ee_rot_err_final_rad", "rotor_thrust_min_n", "rotor_thrust_max_n",
        "rotor_saturated_s", "diverged_at_s")}, "gains": cfg.gains_name}


def span(values, scale=1.0, fmt="{:.1f}") -> str:
    lo, hi = min(values) * scale, max(values) * scale
    return fmt.format(lo) if fmt.format(lo) == fmt.format(hi) else \
        f"{fmt.format(lo)}-{fmt.format(hi)}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", nargs="+", default=["paper", "pelican"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    ap.add_argument("--scenarios", nargs="+", default=BUILTIN_SCENARIOS)
    ap.add_argument("--gains", default=None)
    ap.add_argument("--conditions", default="paper")
    args = ap.parse_args()
    jobs = [(v, s, seed, args.gains, args.conditions) for v in args.vehicles
            for s in args.scenarios for seed in args.seeds]
    with multiprocessing.Pool(2) as pool:
        rows = pool.map(fly, jobs)
    print(f"conditions {args.conditions}, seeds {', '.join(map(str, args.seeds))}\n")
    print("| scenario | vehicle (gains) | stable | EE error max | last 5 s mean | "
          "rotor thrust | saturated (max of a rotor) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for scenario in args.scenarios:
        for vehicle in args.vehicles:
            rs = [r for r in rows if r["scenario"] == scenario and r["vehicle"] == vehicle]
            stable = sum(bool(r["stable"]) for r in rs)
            sat = [max(r["rotor_saturated_s"] or [0.0]) for r in rs]
            print(f"| {scenario} | {vehicle} ({rs[0]['gains']}) | {stable}/{len(rs)} | "
                  f"{span([r['ee_pos_err_max_m'] for r in rs], 1e3, '{:.0f}')} mm / "
                  f"{span([r['ee_rot_err_max_rad'] for r in rs], 1e3, '{:.0f}')} mrad | "
                  f"{span([r['ee_pos_err_final_m'] for r in rs], 1e3)} mm / "
                  f"{span([r['ee_rot_err_final_rad'] for r in rs], 1e3)} mrad | "
                  f"{min(r['rotor_thrust_min_n'] for r in rs):.1f} .. "
                  f"{max(r['rotor_thrust_max_n'] for r in rs):.1f} N | "
                  f"{span(sat, 1.0, '{:.2f}')} s |")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
