"""The sweep driver's own cost per flight, against the number of flights.

    python3 tools/driver_overhead.py N [N ...] [--out DIR]

For each N: a sweep of N in-process flights of a 0.1 s hover (seeds 1..N) flown by the
engine (quadarm_sitl.sweeps.engine.run_flights) on a local Ray instance, with this
process as the driver; prints N, the wall time, the driver's CPU time (this process's:
Ray's own processes and the flights are not in it) per flight, and the time to write the
table. Run it in a network namespace of its own, as the tests run Ray:

    unshare -rn sh -c 'ip link set lo up && exec "$0" "$@"' python3 tools/driver_overhead.py 1000 10000
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

SCENARIO = """\
name = "blip"
description = "hold the start pose for 0.1 s (the driver's cost, not the flight's)"
duration_s = 0.1

[initial]
p_world_m = [0.0, 0.0, 0.0]
euler_zyx_rad = [0.0, 0.0, 0.0]
q_joint_rad = [-1.5707963267948966, -1.5707963267948966, 1.5707963267948966, 0.0, 0.0]

[trajectory]
type = "hover"
"""


def measure(n: int, folder: Path) -> dict:
    from quadarm_sitl.sweeps.engine import run_flights
    from quadarm_sitl.sweeps.results import rows, write_tables
    from quadarm_sitl.sweeps.spec import load_sweep
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "blip.toml").write_text(SCENARIO)
    sweep_file = folder / "sweep.toml"
    sweep_file.write_text(f'[sweep]\nname = "overhead"\n[base]\nscenario = "blip.toml"\n'
                          f'[axes]\nseed = {{range = [1, {n}]}}\n')
    flights = load_sweep(sweep_file).flights()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    summaries = run_flights(flights, folder / "out", progress=False)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    t0 = time.perf_counter()
    write_tables(rows(flights, summaries), folder / "out")
    failed = sum(1 for s in summaries.values() if s.get("error"))
    return {"flights": n, "failed": failed, "wall_s": wall, "driver_cpu_s": cpu,
            "driver_cpu_ms_per_flight": 1e3 * cpu / n,
            "table_s": time.perf_counter() - t0}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("n", type=int, nargs="+")
    p.add_argument("--out", help="folder (default: a temporary one)")
    args = p.parse_args()
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="driver-overhead-"))
    print("flights  failed  wall s  driver CPU s  driver CPU ms/flight  table s")
    for n in args.n:
        r = measure(n, root / str(n))
        print(f"{r['flights']:7d}  {r['failed']:6d}  {r['wall_s']:6.1f}  "
              f"{r['driver_cpu_s']:12.2f}  {r['driver_cpu_ms_per_flight']:20.2f}  "
              f"{r['table_s']:7.2f}", flush=True)


if __name__ == "__main__":
    main()
