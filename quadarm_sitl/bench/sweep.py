"""Many flights at once: `quadarm-sitl sweep` on a local Ray instance against the same
flights flown one after another."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

from quadarm_sitl.bench.flights import CLI, FLOWN

SWEEP_FLIGHTS = 8


def sweep_speedup(folder: Path, quick: bool, vehicle: str | None = None) -> dict:
    """One measurement: 8 in-process flights (seeds 1..8 of the paper task, short_hop when
    `quick`) by `quadarm-sitl sweep SWEEP.toml --out DIR` (a local Ray instance, started
    and stopped by the command: all of it is timed), then the same 8 flights
    (DIR/flights/<id>/run.toml) by `quadarm-sitl run --transport inproc --config ...`, one
    after another. The flights use the paper controller (a sweep has no --controller)."""
    import tomli_w

    from quadarm_sitl.config.files import VEHICLES
    folder.mkdir(parents=True, exist_ok=True)
    base = {"scenario": "builtin:short_hop" if quick else "builtin:paper_helix"}
    if vehicle:
        base["vehicle"] = vehicle if vehicle in VEHICLES else str(Path(vehicle).resolve())
    sweep_file = folder / "sweep.toml"
    sweep_file.write_text(tomli_w.dumps({"sweep": {"name": "bench"}, "base": base,
                                         "axes": {"seed": {"range": [1, SWEEP_FLIGHTS]}}}))
    out = folder / "out"
    t0 = time.perf_counter()
    proc = subprocess.run([*CLI, "sweep", str(sweep_file), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=3600)
    sweep_s = time.perf_counter() - t0
    flights = sorted(p.parent for p in (out / "flights").glob("*/summary.json")) \
        if out.exists() else []
    if proc.returncode != 0 or len(flights) != SWEEP_FLIGHTS:
        raise RuntimeError(f"bench sweep failed ({len(flights)} flights): "
                           f"{proc.stderr[-2000:]}")
    failed = [f.name for f in flights if json.loads((f / "summary.json").read_text()).get("error")]
    if failed:
        raise RuntimeError(f"bench sweep: flights {failed} failed (see {out})")
    t0 = time.perf_counter()
    for f in flights:
        one = subprocess.run([*CLI, "run", "--transport", "inproc", "--config",
                              str(f / "run.toml"), "--no-log", "--quiet"],
                             capture_output=True, text=True, timeout=3600)
        if one.returncode not in FLOWN:                  # however it flew: a flight
            raise RuntimeError(f"bench run {f / 'run.toml'} failed: {one.stderr[-2000:]}")
    serial_s = time.perf_counter() - t0
    return {"sweep_s": sweep_s, "serial_s": serial_s, "ratio": sweep_s / serial_s}
