"""The in-process tick in ABA units of instructions, counted by valgrind's callgrind.

Time on a shared machine is not repeatable, CPU time neither: a neighbour that shares the
caches slows a tick of Python glue more than the compact ABA call it is divided by (the
same tick read 108-114 ABA units of CPU time quiet, 121-138 beside other work). An
instruction count is the same whatever runs beside it (the practice of performance CI
on shared runners: cachegrind or callgrind counts), so a bound on it can fail only for a
change of the code. It does not see a change that costs cache misses, not instructions;
`quadarm-sitl bench` keeps reporting time.

`tick_instructions_in_aba_units` runs this module under callgrind with instrumentation
off (the imports and the set-up run at valgrind's uninstrumented speed) and, in it:
counts the instructions of `calls` ABA calls on the run's plant model (as
quadarm_sitl.bench.tick_cost's unit), then those of `ticks` ticks of the paper task in
process (from the end of tick 0: the building of the flight and its first tick are left
out), each block less the cost of its own bracket (callgrind_control's round trip,
counted on an empty block). PYTHONHASHSEED is fixed: the count repeats to within a few
thousandths.

`slowdown_aba` adds that many ABA calls to every plant step (the check that the measure
sees a slowdown of that size).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD_TIMEOUT_S = 900.0


def _callgrind(*args: str) -> None:
    subprocess.run(["callgrind_control", *args, str(os.getpid())], check=True,
                   capture_output=True)


def _child(calls: int, ticks: int, slowdown_aba: int) -> None:
    """Under callgrind: the blocks, each ended by a dump (the dumps' order: empty, aba,
    ticks)."""
    import numpy as np
    import pinocchio as pin

    from quadarm_sim.plant import Plant
    from quadarm_sitl.bench.tick_cost import aba_unit_args
    from quadarm_sitl.config import load_run_config
    from quadarm_sitl.flight.inproc import run_inproc

    cfg = load_run_config()
    model, data, q, v, tau = aba_unit_args(cfg)
    pin.aba(model, data, q, v, tau)
    if slowdown_aba:
        step = Plant.step

        def slow_step(p, *args):
            extra = p.model.createData()
            for _ in range(slowdown_aba):
                pin.aba(p.model, extra, p.q, p.v, np.zeros(p.model.nv))
            step(p, *args)
        Plant.step = slow_step

    _callgrind("--instr=on")
    _callgrind("--zero")
    _callgrind("--dump=empty")
    for _ in range(calls):
        pin.aba(model, data, q, v, tau)
    _callgrind("--dump=aba")

    flown = [0]

    def on_tick(k: int, _n: int) -> None:
        flown[0] = k + 1
        if k == 0:
            _callgrind("--zero")
        elif k == ticks:
            _callgrind("--dump=ticks")

    run_inproc(cfg, on_tick=on_tick,
               stop_requested=lambda: "enough" if flown[0] > ticks else None)
    _callgrind("--instr=off")
    if flown[0] <= ticks:
        raise SystemExit(f"the flight ended after {flown[0]} ticks, before {ticks + 1}")


def _dump_totals(out_dir: Path) -> dict[str, int]:
    """The instruction count of each dump, by its name."""
    totals = {}
    for path in out_dir.glob("cg.out.*"):
        text = path.read_text()
        name = re.search(r"^desc: Trigger: Client Request: (\S+)|^desc: Trigger: dump (\S+)",
                         text, re.M)
        total = re.search(r"^totals: (\d+)", text, re.M)
        if name and total:
            totals[name.group(1) or name.group(2)] = int(total.group(1))
    return totals


def tick_instructions_in_aba_units(ticks: int = 1500, calls: int = 5000,
                                   slowdown_aba: int = 0) -> dict:
    """{"aba_instructions", "tick_instructions", "tick_aba"} of the default run file's
    flight (see the module's docstring). Raises RuntimeError when valgrind is missing or
    the child fails (with its output)."""
    valgrind = shutil.which("valgrind")
    if valgrind is None or shutil.which("callgrind_control") is None:
        raise RuntimeError("valgrind (with callgrind_control) is not installed")
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = Path(tmp)
        env = dict(os.environ, PYTHONHASHSEED="0")
        proc = subprocess.run(
            [valgrind, "--tool=callgrind", "--instr-atstart=no",
             f"--callgrind-out-file={out_dir / 'cg.out'}",
             sys.executable, "-P", "-m", "quadarm_sitl.bench.instructions",
             str(calls), str(ticks), str(slowdown_aba)],
            capture_output=True, text=True, env=env, timeout=CHILD_TIMEOUT_S)
        totals = _dump_totals(out_dir)
    if proc.returncode != 0 or not {"empty", "aba", "ticks"} <= totals.keys():
        raise RuntimeError(f"the counted flight failed (exit {proc.returncode}, dumps "
                           f"{sorted(totals)}):\n{proc.stdout[-2000:]}{proc.stderr[-3000:]}")
    bracket = totals["empty"]
    aba = (totals["aba"] - bracket) / calls
    tick = (totals["ticks"] - bracket) / ticks
    return {"aba_instructions": aba, "tick_instructions": tick, "tick_aba": tick / aba,
            "ticks": ticks, "calls": calls, "slowdown_aba": slowdown_aba}


if __name__ == "__main__":
    if len(sys.argv) == 4:
        _child(*(int(a) for a in sys.argv[1:]))
    else:
        print(json.dumps(tick_instructions_in_aba_units()))
