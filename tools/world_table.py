#!/usr/bin/env python3
"""The world's built-ins (wind, payload, contact) on each built-in vehicle over several
seeds, in process: the table of docs/gains.md, "The world pushes back".

For each scenario and vehicle: how many flights stay stable, the EE errors (peak, last
5 s), the rotor range, and what the world did (peak wind, mean and peak contact force,
time in contact), worst or range over the seeds.

Usage: python tools/world_table.py [--vehicles paper pelican] [--seeds 1 2 3 4 5]
           [--scenarios NAME ...] [--gains PROFILE]
Each vehicle flies its own gain profile (paper: default, pelican: pelican) unless --gains.
"""

import argparse
import multiprocessing

from quadarm_sitl.commands.loading import vehicle_overrides
from quadarm_sitl.config import load_run_config
from quadarm_sitl.flight.inproc import run_inproc
from scenario_table import span          # tools/, beside this script

WORLD_BUILTINS = ["hover_in_gusts", "helix_in_wind", "pick_and_place", "push_wall"]


def fly(job: tuple) -> dict:
    vehicle, scenario, seed, gains = job
    cfg = load_run_config(overrides={**vehicle_overrides(vehicle, gains),
                                     "scenario": scenario, "seed": seed})
    s = run_inproc(cfg)
    return {"vehicle": vehicle, "scenario": scenario, "gains": cfg.gains_name, **s}


def row(runs: list[dict]) -> str:
    r0 = runs[0]
    stable = [r for r in runs if r["stable"]]
    head = f"| {r0['scenario'].removeprefix('builtin:')} | {r0['vehicle']} | {r0['gains']} | " \
           f"{len(stable)}/{len(runs)} |"
    if not stable:
        when = span([r["diverged_at_s"] for r in runs], fmt="{:.2f}")
        return head + f" diverged at {when} s ({runs[0]['divergence_kind']}) | | | |"
    w = [r["world"] for r in stable]
    return head + " ".join([
        f" {span([r['ee_pos_err_max_m'] for r in stable], 1e3)} mm /"
        f" {span([r['ee_rot_err_max_rad'] for r in stable], 1e3)} mrad |",
        f" {span([r['ee_pos_err_final_m'] for r in stable], 1e3)} mm /"
        f" {span([r['ee_rot_err_final_rad'] for r in stable], 1e3)} mrad |",
        f" {min(r['rotor_thrust_min_n'] for r in stable):.1f} .. "
        f"{max(r['rotor_thrust_max_n'] for r in stable):.1f} N |",
        f" wind {span([x['wind_speed_max_m_s'] for x in w], fmt='{:.2f}')} m/s;"
        f" contact {span([x['contact_force_mean_n'] for x in w], fmt='{:.2f}')} N mean,"
        f" {span([x['contact_force_max_n'] for x in w], fmt='{:.2f}')} N peak,"
        f" {span([x['contact_time_s'] for x in w], fmt='{:.2f}')} s |"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", nargs="+", default=["paper", "pelican"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    ap.add_argument("--scenarios", nargs="+", default=WORLD_BUILTINS,
                    help="built-in names or scenario files")
    ap.add_argument("--gains", default=None)
    args = ap.parse_args()
    scenarios = [s if s.endswith(".toml") else f"builtin:{s}" for s in args.scenarios]
    jobs = [(v, s, seed, args.gains) for s in scenarios for v in args.vehicles
            for seed in args.seeds]
    with multiprocessing.Pool(2) as pool:
        runs = pool.map(fly, jobs)
    print("| scenario | vehicle | gains | stable | EE error peak | EE error, last 5 s |"
          " rotors | the world |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for s in scenarios:
        for v in args.vehicles:
            print(row([r for r in runs if r["scenario"] == s and r["vehicle"] == v]), flush=True)


if __name__ == "__main__":
    main()
