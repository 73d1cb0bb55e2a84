"""Whole flights as the user flies them (`quadarm-sitl run` processes), for the bench:
one flight's summary, and lockstep pairs contending for the machine."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from quadarm_sitl.exits import EXIT_DIVERGED, EXIT_SETTLED, EXIT_UNSETTLED

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
# A flight that flew to its end is a measurement, however it flew: settled, stable but not
# settled, or diverged (a real-time flight on a loaded machine may).
FLOWN = (EXIT_SETTLED, EXIT_UNSETTLED, EXIT_DIVERGED)


def run_flight(args: list[str], tmp: Path, name: str) -> dict:
    out = tmp / f"{name}.json"
    proc = subprocess.run([*CLI, "run", "--quiet", "--summary", str(out), *args],
                          capture_output=True, text=True, timeout=3600)
    if proc.returncode not in FLOWN or not out.exists():
        raise RuntimeError(f"bench run {' '.join(args)} failed (exit {proc.returncode}): "
                           f"{(proc.stderr or proc.stdout)[-2000:]}")
    return json.loads(out.read_text())


CONTENDING_PAIRS = 4


def contention(tmp: Path, args: list[str]) -> dict:
    """One lockstep pair alone, then CONTENDING_PAIRS at once (each `run` in its own
    network namespace, log off): the sum of their RTFs over the RTF alone, and whether
    every flight equals the one alone (lockstep under load)."""
    alone = run_flight([*args, "--no-log"], tmp, "alone")
    procs, outs = [], []
    for i in range(CONTENDING_PAIRS):
        out = tmp / f"pair{i}.json"
        outs.append(out)
        procs.append(subprocess.Popen([*CLI, "run", "--quiet", "--no-log", "--summary",
                                       str(out), *args], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True))
    for p in procs:
        _out, err = p.communicate(timeout=3600)
        if p.returncode != 0:
            raise RuntimeError(f"bench contention run failed: {err[-2000:]}")
    pairs = [json.loads(o.read_text()) for o in outs]
    metrics = ("ee_pos_err_max_m", "ee_rot_err_max_rad", "rotor_thrust_min_n",
               "rotor_thrust_max_n", "ee_pos_err_final_m")
    return {"alone_rtf": alone["rtf"], "total_rtf": sum(s["rtf"] for s in pairs),
            "ratio": sum(s["rtf"] for s in pairs) / alone["rtf"],
            "identical": all(all(s[k] == alone[k] for k in metrics) for s in pairs)}
