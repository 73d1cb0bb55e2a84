#!/usr/bin/env python3
"""How much loop delay a gain profile flies with: the in-process loop with an added delay.

The commands of tick k act at tick k + d (a delay line of d control ticks, 4 ms each at
250 Hz), which is what a wire with d * 4 ms of round-trip delay does to the loop: in real
time the controller answers each tick with the data it carries, so a delay on the way out
and one on the way back add up. Paper conditions; the run stops at the divergence limits.

Usage: python tools/delay_sweep.py [--vehicle paper|pelican] [--gains default] [--seeds 1 2 3] [--delays 0 5 10 15 18]
           [--set pitch_kp=15 ...]
"""

import argparse
import collections
import dataclasses

import numpy as np

from quadarm_iface.types import Commands
from quadarm_sitl.commands.loading import vehicle_overrides
from quadarm_sitl.config import load_run_config
from quadarm_sitl.flight.controllers import build_controller
from quadarm_sitl.flight.inproc import run_inproc


class DelayedCommands:
    """The paper's controller behind a delay line: the commands of tick k act at k + d;
    before the first of them lands, the hover share of the weight (the failsafe's)."""

    def __init__(self, cfg, delay_ticks: int):
        self.controller = build_controller(cfg)
        self.delay_ticks = delay_ticks
        self.line = collections.deque()          # (tick it acts at, commands)
        weight_n = cfg.vehicle.total_mass_kg * cfg.vehicle.gravity_m_s2
        self.held = Commands(np.full(4, weight_n / 4.0), np.zeros(5))
        self.tick = 0

    def internals(self) -> dict | None:
        return self.controller.internals()

    def step(self, t_s: float, meas) -> Commands:
        self.line.append((self.tick + self.delay_ticks, self.controller.step(t_s, meas)))
        while self.line and self.line[0][0] <= self.tick:
            self.held = self.line.popleft()[1]
        self.tick += 1
        return self.held


def fly_with_delay(cfg, delay_ticks: int) -> dict:
    return run_inproc(cfg, controller=DelayedCommands(cfg, delay_ticks))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", default=None,
                    help="the profile (default: the vehicle's, `default` for the paper's)")
    ap.add_argument("--vehicle", default="paper", help="paper | pelican | a vehicle TOML")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--delays", type=int, nargs="+", default=[0, 5, 10, 15, 18],
                    help="added loop delay in control ticks (4 ms at 250 Hz)")
    ap.add_argument("--set", nargs="*", default=[], metavar="GAIN=VALUE",
                    help="override gains of the profile, e.g. pitch_kp=15")
    args = ap.parse_args()
    cfg = load_run_config(overrides=vehicle_overrides(args.vehicle, args.gains))
    over = {k: float(v) for k, v in (item.split("=", 1) for item in args.set)}
    cfg = dataclasses.replace(cfg, gains=dataclasses.replace(cfg.gains, **over))
    tick_ms = 1e3 / cfg.conditions.control_rate_hz
    print("delay_ms seed  stable  flew_s  ee_pos_max_m  ee_rot_max_rad  ee_pos_final_m  "
          "thrust_n")
    for d in args.delays:
        for seed in args.seeds:
            s = fly_with_delay(dataclasses.replace(cfg, seed=seed), d)
            print(f"{d * tick_ms:8.0f} {seed:4d}  {str(s['stable']):6s}  {s['sim_time_s']:6.2f}  "
                  f"{s['ee_pos_err_max_m']:12.3f}  {s['ee_rot_err_max_rad']:14.3f}  "
                  f"{s['ee_pos_err_final_m']:14.4f}  {s['rotor_thrust_min_n']:6.1f} .. "
                  f"{s['rotor_thrust_max_n']:.1f}", flush=True)


if __name__ == "__main__":
    main()
