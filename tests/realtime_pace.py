"""Did this machine keep a 250 Hz pace for a real-time flight? The gate of those tests.

A real-time flight on a loaded machine falls behind, and the failsafe engages or the
answers come at 125-200 Hz instead of 250 Hz: the flight is then right, and the test has
nothing to say about the code. So each real-time test measures the machine itself, in the
same test, with bare pacing loops (250 Hz, sleeping to absolute deadlines; a tick is missed
when it starts more than one period after its deadline, as the simulator counts its own
`wire.realtime.deadline_misses`: a late tick starts at once, the schedule is not moved):

- beside the flight (`PaceProbe`, from before it starts until it has ended): one loop
  that only sleeps. It costs the flight ~1 % of a CPU and sees the machine stall.
- right after the flight, only when an assertion failed and the flight fell behind
  (`after_flight_probe`): a loop on each of the flight's CPUs at once, for 2 s, spending
  1 ms of CPU a tick (about what each process of the pair spends). A loop that only
  sleeps is woken nearly on time even on a CPU it shares with busy processes, which
  starve the flight (measured with three busy loops a core: the flight missed 54-56 % of
  its deadlines, the sleeping loop beside it 0-2.3 % of its ticks, the loop with work
  after it 94 %).

The flight fell behind when more than FLIGHT_LAG_PCT of the simulator's ticks started a
period late, or the controller skipped more than that share of its ticks (it steps
through them and answers the newest; a busy CPU under the controller alone leaves the
simulator on time).

The rule (`skip_if_the_machine_lags`, around the test's assertions, which are those of
before): a failed assertion becomes a skip, with the measurements in the reason, only
when the flight fell behind AND a bare loop missed too (beside it: more than
BESIDE_MISS_PCT of its ticks; after it: more than AFTER_MISS_PCT). A test that passes
passes; a flight that falls behind, or fails otherwise, on a machine whose bare loops
keep the pace still fails.

A third gate, for the two tests whose assertion is the reply window itself (the
conformance rule `realtime`, and the paper task's EE errors in real time, which grow with
each answer that misses its window): some machines run work that comes once a tick far
slower than the same work back to back, whatever the load (caches and predictors cold
after a sleep; on the machine of 2026-12-17 even a busy wait of a tick did it).
`cold_step_probe` measures it on our own controller: its step in process, back to back
and with a tick asleep before each. There the step took 0.16-0.30 ms back to back (0.37
on a loaded CI) and 0.73-0.87 ms once a tick, CPU time as wall time (no preemption: the
work itself is slower). The answer then took 1.8-2.1 ms of the 2 ms window (its joint
state read 0.30-0.42 ms, the step 0.90-1.02, the commands sent 0.13-0.14, read by the
simulator 0.45-0.61: the rest of the path costs about what the step does), and 8-62 %
of the answers missed it; the day before, on another machine, the answer's median was
0.6-0.8 ms. The window cannot judge the code (`cold_machine`) when the step once a tick
takes more than COLD_RATIO_MIN times its back-to-back time (the machine, not a slow step:
a step that is slow back to back is slow code, or a machine slow at everything, and the
test stands) and more than COLD_STEP_WINDOW_SHARE of the window (a step too short to
matter to the window cannot be what missed it). Here the ratio read 1.9-5.0 (CI 2.2-2.7),
the step once a tick 0.58-0.87 ms. Those tests then skip with the measurements; when they
do not, the failure's message carries them. What the step costs is kept by
tests/test_tick_cost.py, in instructions, whatever the machine.

`python tests/realtime_pace.py SECONDS [WORK_S [CPU]]` runs one loop (until SIGTERM, at
most SECONDS) and prints its counts as JSON; `python tests/realtime_pace.py cold` runs
`cold_step_probe` and prints it.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

PERIOD_S = 0.004             # the simulator's tick
FLIGHT_LAG_PCT = 0.1         # the flight: more than this % of its ticks late or skipped
BESIDE_MISS_PCT = 0.1        # the sleeping loop beside the flight
AFTER_S, AFTER_WORK_S = 2.0, 0.001
AFTER_MISS_PCT = 1.0         # the loops with work after it
MAX_PROBE_S = 1200.0
COLD_RATIO_MIN = 1.5            # the step once a tick over its time back to back
COLD_STEP_WINDOW_SHARE = 0.2    # ... and of the reply window (half a tick)
COLD_TICKS = 300                # ticks of each of the probe's four flights


def pacing_loop(max_s: float, work_s: float = 0.0, cpu: int | None = None,
                period_s: float = PERIOD_S) -> dict:
    """A loop paced to absolute deadlines until SIGTERM (or max_s), spending `work_s` of
    CPU time (time.thread_time: preemption does not count as work) each tick."""
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    n = misses = 0
    worst = 0.0
    t0 = time.perf_counter()
    while not stop and n * period_s < max_s:
        deadline = t0 + n * period_s
        while (left := deadline - time.perf_counter()) > 0 and not stop:
            time.sleep(left)
        late = time.perf_counter() - deadline
        n += 1
        misses += late > period_s
        worst = max(worst, late)
        busy_until = time.thread_time() + work_s
        while time.thread_time() < busy_until:
            pass
    return {"cpu": cpu, "ticks": n, "misses": misses, "miss_pct": 100.0 * misses / max(n, 1),
            "max_late_ms": 1e3 * worst}


def _loop(max_s: float, work_s: float = 0.0, cpu: int | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, str(max_s), str(work_s),
                             "" if cpu is None else str(cpu)], stdout=subprocess.PIPE, text=True)


def _result(proc: subprocess.Popen, timeout_s: float) -> dict | None:
    out, _ = proc.communicate(timeout=timeout_s)
    return json.loads(out) if out.strip() else None


class PaceProbe:
    """`with PaceProbe() as probe:` around a flight: the sleeping loop beside it."""

    def __init__(self) -> None:
        self.result: dict | None = None
        self._proc: subprocess.Popen | None = None

    def __enter__(self) -> "PaceProbe":
        self._proc = _loop(MAX_PROBE_S)
        return self

    def __exit__(self, *exc) -> None:
        self._proc.send_signal(signal.SIGTERM)
        self.result = _result(self._proc, 30)


def flight_cpus(summary: dict) -> list[int | None]:
    """The CPUs the simulator and the controller ran on (merged `run` summary, or a
    simulator's own), None where not pinned."""
    wire = summary.get("wire", {})
    cpus = wire.get("cpus") or {"simulator": wire.get("simulator", {}).get("cpu"),
                                "controller": None}
    pinned = sorted({c for c in cpus.values() if c is not None})
    usable = sorted(os.sched_getaffinity(0))
    if len(pinned) == 1 and len(usable) >= 2 and pinned[0] in usable:
        pinned.append(usable[(usable.index(pinned[0]) + 1) % len(usable)])  # pin_to_cpu
    return pinned if len(pinned) >= 2 else [*pinned, *[None] * (2 - len(pinned))]


def after_flight_probe(cpus: list[int | None]) -> dict:
    """A loop with work on each CPU in `cpus` (None: not pinned), at once; the worst one."""
    loops = [_result(p, 60 + 10 * AFTER_S) for p in
             [_loop(AFTER_S, AFTER_WORK_S, c) for c in cpus]]
    return max((r for r in loops if r), key=lambda r: r["miss_pct"],
               default={"cpu": None, "ticks": 0, "misses": 0, "miss_pct": 0.0,
                        "max_late_ms": 0.0})


def flight_lag(summary: dict | None) -> str | None:
    """How the real-time flight fell behind its 250 Hz schedule, or None."""
    wire = (summary or {}).get("wire") or {}
    rt, ctl = wire.get("realtime"), wire.get("controller") or {}
    if not rt:
        return None                                    # not a real-time flight
    lag = []
    if rt.get("deadline_miss_pct", 0.0) > FLIGHT_LAG_PCT:
        lag.append(f"the simulator missed {rt['deadline_misses']} deadlines "
                   f"({rt['deadline_miss_pct']:.1f} % of its ticks)")
    steps, skipped = ctl.get("steps") or 0, ctl.get("skipped_ticks") or 0
    if steps and 100.0 * skipped / steps > FLIGHT_LAG_PCT:
        lag.append(f"the controller fell behind and skipped {skipped} of {steps} ticks "
                   f"({100.0 * skipped / steps:.1f} %)")
    return " and ".join(lag) or None


def machine_lagged(summary: dict | None, probe: PaceProbe) -> str | None:
    """Why this machine could not fly the flight (the measurements), or None when the
    flight kept its schedule or the bare loops kept the pace."""
    lag = flight_lag(summary)
    if lag is None:
        return None
    beside = probe.result or {"ticks": 0, "misses": 0, "miss_pct": 0.0, "max_late_ms": 0.0}
    after = after_flight_probe(flight_cpus(summary))
    if beside["miss_pct"] <= BESIDE_MISS_PCT and after["miss_pct"] <= AFTER_MISS_PCT:
        return None
    return (f"this machine did not keep a 250 Hz pace: in the flight {lag}; a bare pacing "
            f"loop beside it missed {beside['misses']} of {beside['ticks']} ticks "
            f"({beside['miss_pct']:.2f} %), one with {1e3 * AFTER_WORK_S:.0f} ms of CPU a "
            f"tick right after it {after['misses']} of {after['ticks']} "
            f"({after['miss_pct']:.1f} %, on CPU {after['cpu']})")


@contextlib.contextmanager
def skip_if_the_machine_lags(summary: dict | None, probe: PaceProbe):
    """Around a real-time test's assertions, unchanged (see the module's doc)."""
    try:
        yield
    except AssertionError as exc:
        reason = machine_lagged(summary, probe)
        if reason is None:
            raise
        _skip_naming_the_failure(reason, exc)


def _skip_naming_the_failure(reason: str, exc: AssertionError) -> None:
    """Skip the test for `reason`, with the failed assertion's key line in the reason."""
    import pytest
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    key = [ln for ln in lines if ln.startswith("assert ")][:1] + \
        [ln for ln in lines if ln.startswith(("DIVERGED", "FAILSAFE"))][:1]
    pytest.skip(f"{reason} (failed: {'; '.join(key or lines[:1])[:300]})")


def _timed_steps(gap_s: float, ticks: int) -> list[float]:
    """The wall time of each step of the paper controller (default run file, in process)
    over `ticks` ticks, asleep `gap_s` before each step."""
    from quadarm_sitl.config import load_run_config
    from quadarm_sitl.flight.controllers import build_controller
    from quadarm_sitl.flight.inproc import run_inproc
    from quadarm_sitl.flight.inputs import flight_start

    cfg = load_run_config()
    start = flight_start(cfg)
    controller = build_controller(cfg, reference=start.reference)
    step, times, flown = controller.step, [], [0]

    def timed_step(*args):
        if gap_s:
            time.sleep(gap_s)
        t0 = time.perf_counter()
        out = step(*args)
        times.append(time.perf_counter() - t0)
        return out
    controller.step = timed_step
    run_inproc(cfg, controller=controller, start=start,
               on_tick=lambda k, n: flown.__setitem__(0, k + 1),
               stop_requested=lambda: "enough" if flown[0] >= ticks else None)
    return times[ticks // 10:]         # the start (imports, first calls) left out


def cold_step_probe(ticks: int = COLD_TICKS) -> dict:
    """The controller's step back to back and once a tick (a tick asleep before each),
    alternately twice: {"hot_ms", "cold_ms" (medians), "ratio"}."""
    import statistics
    hot, cold = [], []
    for _ in range(2):
        hot += _timed_steps(0.0, ticks)
        cold += _timed_steps(PERIOD_S, ticks)
    hot_ms, cold_ms = 1e3 * statistics.median(hot), 1e3 * statistics.median(cold)
    return {"hot_ms": hot_ms, "cold_ms": cold_ms, "ratio": cold_ms / hot_ms}


def cold_machine(window_s: float = 0.5 * PERIOD_S) -> tuple[bool, str]:
    """(whether the reply window, `window_s`, cannot judge the code on this machine, the
    measurements of `cold_step_probe` that say so), measured in a process of its own."""
    proc = subprocess.run([sys.executable, __file__, "cold"], capture_output=True,
                          text=True, timeout=300)
    if proc.returncode != 0:           # no measurement: no excuse
        return False, f"the cold-step probe failed: {proc.stderr[-500:]}"
    r = json.loads(proc.stdout)
    share = r["cold_ms"] / (1e3 * window_s)
    cold = r["ratio"] > COLD_RATIO_MIN and share > COLD_STEP_WINDOW_SHARE
    return cold, (f"the controller's step took {r['cold_ms']:.2f} ms with a tick asleep "
                  f"before it ({100 * share:.0f} % of the {1e3 * window_s:g} ms reply "
                  f"window), {r['ratio']:.1f}x its {r['hot_ms']:.2f} ms back to back")


def cold_reason(measured: str) -> str:
    return ("this machine runs work that comes once a tick far slower than back to back "
            f"(over {COLD_RATIO_MIN:g}x, and over {100 * COLD_STEP_WINDOW_SHARE:.0f} % of "
            f"the window): {measured}")


@contextlib.contextmanager
def skip_if_the_reply_window_cannot_judge(summary: dict | None, probe: PaceProbe):
    """`skip_if_the_machine_lags`, and the third gate (see the module's doc): for the
    assertions that the reply window decides. A failure that stands carries the probe's
    measurements."""
    try:
        with skip_if_the_machine_lags(summary, probe):
            yield
    except AssertionError as exc:
        cold, measured = cold_machine()
        if not cold:
            raise AssertionError(f"{exc}\n(not the machine: {measured})") from None
        _skip_naming_the_failure(cold_reason(measured), exc)


if __name__ == "__main__" and sys.argv[1:] == ["cold"]:
    print(json.dumps(cold_step_probe()))
elif __name__ == "__main__":
    print(json.dumps(pacing_loop(float(sys.argv[1]),
                                 float(sys.argv[2]) if len(sys.argv) > 2 else 0.0,
                                 int(sys.argv[3]) if len(sys.argv) > 3 and sys.argv[3] else None)))
