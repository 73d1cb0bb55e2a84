"""The one gate of the real-time tests: did this machine keep the flight's pace?

A real-time flight is paced by the wall clock: a tick every control period, its answer
due within the reply window ([wire] realtime_reply_window, a share of the tick). A
machine that cannot give the two processes their CPU in time makes the simulator's ticks
start late, the controller skip ticks and the answers miss their window, whatever the
code: the test then has nothing to say about the code. So every real-time test measures
the machine itself, in the same test, with bare pacing loops that run none of the code
under test (at the shipped run's control rate, PERIOD_S: the simulator's schedule and
its deadline-miss rule, quadarm_sitl.wire.pacing, as it counts its own
`wire.realtime.deadline_misses`):

- beside the flight (`PaceProbe`, from before it starts until it has ended): one loop
  that only sleeps: it takes little CPU from the flight and sees the machine stall.
- right after the flight, only when an assertion failed and the flight fell behind
  (`after_flight_probe`): a loop on each of the flight's CPUs at once, for AFTER_S,
  spending AFTER_WORK_S of CPU a tick (of the order each process of the pair spends). A
  loop that only sleeps is woken nearly on time even on a CPU it shares with busy
  processes, which starve the flight; a loop that must also work each tick is starved
  as the flight is.

The rule (`skip_if_the_machine_lags`, around a test's assertions): a failed assertion
becomes a skip, with the measurements in the reason, only when both
- the flight fell behind (`flight_lag`): more than FLIGHT_LAG_PCT of the simulator's ticks
  started a period late, or of the controller's ticks were skipped (it steps through them
  and answers the newest), or of the ticks went without a new answer in the reply window;
- and a bare loop missed its pace too (`machine_missed_its_pace`): beside the flight
  more than BESIDE_MISS_PCT of its ticks, or after it more than AFTER_MISS_PCT.
A test that passes passes. A flight that falls behind, or fails otherwise, on a machine
whose bare loops keep the pace fails: late answers there are the code's. Nothing here
times the code under test, so no slowness of the code can excuse itself; what the
controller's step costs is kept, in instructions, by tests/test_tick_cost.py.

A real-time flight belongs to the suite's serial phase (README, "Run the tests"): the gate
fails a test that flies one without the `realtime` marker (tests/conftest.py says, before
each test, whether it carries it).

`python tests/realtime_pace.py SECONDS [WORK_S [CPU]]` runs one loop (until SIGTERM, at
most SECONDS) and prints its counts as JSON.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

from quadarm_sitl.config import shipped_control_rate_hz
from quadarm_sitl.wire import pacing

PERIOD_S = 1.0 / shipped_control_rate_hz()   # the simulator's tick
FLIGHT_LAG_PCT = 0.1         # the flight: over this % of its ticks late, skipped or unanswered
BESIDE_MISS_PCT = 0.1        # the sleeping loop beside the flight
AFTER_S, AFTER_WORK_S = 2.0, 0.001
AFTER_MISS_PCT = 1.0         # the loops with work after it
MAX_PROBE_S = 1200.0
MISSED_PACE = f"this machine did not keep a {1.0 / PERIOD_S:g} Hz pace"
NO_LOOP = {"cpu": None, "ticks": 0, "misses": 0, "miss_pct": 0.0, "max_late_ms": 0.0}

# whether the running test carries the `realtime` marker (set by tests/conftest.py; None
# outside a test run)
running_test_is_marked: bool | None = None


def pacing_loop(max_s: float, work_s: float = 0.0, cpu: int | None = None,
                period_s: float = PERIOD_S) -> dict:
    """The simulator's pacing (quadarm_sitl.wire.pacing) until SIGTERM (or max_s),
    spending `work_s` of CPU time (time.thread_time: preemption does not count as work)
    each tick."""
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})

    def work() -> None:
        busy_until = time.thread_time() + work_s
        while time.thread_time() < busy_until:
            pass
    ticks = pacing.pacing_loop(period_s, lambda k: not stop and k * period_s < max_s, work)
    n = len(ticks.starts_s)
    misses, miss_pct = pacing.deadline_misses(ticks.starts_s, ticks.origin_s, period_s)
    late = pacing.lateness_s(ticks.starts_s, ticks.origin_s, period_s)
    return {"cpu": cpu, "ticks": n, "misses": misses, "miss_pct": miss_pct,
            "max_late_ms": 1e3 * float(late.max(initial=0.0))}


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
    return max((r for r in loops if r), key=lambda r: r["miss_pct"], default=NO_LOOP)


def _pct(part: int, whole: int) -> float:
    return 100.0 * part / whole if whole else 0.0


def flight_lag(summary: dict | None) -> str | None:
    """How the real-time flight fell behind its schedule, or None (also for a
    flight that is not a real-time one, or left no summary)."""
    wire = (summary or {}).get("wire") or {}
    rt, ctl, lk = wire.get("realtime"), wire.get("controller") or {}, wire.get("lockstep") or {}
    if not rt:
        return None
    lag = []
    if rt.get("deadline_miss_pct", 0.0) > FLIGHT_LAG_PCT:
        lag.append(f"the simulator missed {rt['deadline_misses']} deadlines "
                   f"({rt['deadline_miss_pct']:.2f} % of its ticks)")
    steps, skipped = ctl.get("steps") or 0, ctl.get("skipped_ticks") or 0
    if _pct(skipped, steps) > FLIGHT_LAG_PCT:
        lag.append(f"the controller fell behind and skipped {skipped} of {steps} ticks "
                   f"({_pct(skipped, steps):.2f} %)")
    ticks, missed = lk.get("ticks") or 0, lk.get("missed") or 0
    if _pct(missed, ticks) > FLIGHT_LAG_PCT:
        lag.append(f"{missed} of {ticks} ticks had no new answer in the reply window "
                   f"({_pct(missed, ticks):.2f} %)")
    return " and ".join(lag) or None


def machine_missed_its_pace(beside: dict, after: dict) -> bool:
    """Whether a bare loop missed the pace: the sleeping one beside the flight, or the
    worst of those with work after it."""
    return beside["miss_pct"] > BESIDE_MISS_PCT or after["miss_pct"] > AFTER_MISS_PCT


def lag_reason(lag: str | None, beside: dict, after: dict) -> str | None:
    """The gate's verdict on measurements: why the machine could not judge the flight
    (`lag`, from `flight_lag`, and the two loops' counts), or None when the flight kept
    its schedule or the bare loops kept the pace."""
    if lag is None or not machine_missed_its_pace(beside, after):
        return None
    return (f"{MISSED_PACE}: in the flight {lag}; a bare pacing loop beside it missed "
            f"{beside['misses']} of {beside['ticks']} ticks ({beside['miss_pct']:.2f} %, "
            f"limit {BESIDE_MISS_PCT:g} %), one with {1e3 * AFTER_WORK_S:.0f} ms of CPU a "
            f"tick right after it {after['misses']} of {after['ticks']} "
            f"({after['miss_pct']:.1f} %, limit {AFTER_MISS_PCT:g} %, on CPU {after['cpu']})")


def machine_lagged(summary: dict | None, probe: PaceProbe) -> str | None:
    """`lag_reason` for this flight and this machine: the loop beside the flight, and
    the loops after it, run only when the flight fell behind."""
    lag = flight_lag(summary)
    if lag is None:
        return None
    return lag_reason(lag, probe.result or NO_LOOP, after_flight_probe(flight_cpus(summary)))


@contextlib.contextmanager
def skip_if_the_machine_lags(summary: dict | None, probe: PaceProbe):
    """Around a real-time test's assertions (see the module's doc): a failed assertion
    stands unless the flight fell behind and a bare loop missed the pace too."""
    _fail_unless_marked(summary)
    try:
        yield
    except AssertionError as exc:
        reason = machine_lagged(summary, probe)
        if reason is None:
            raise
        _skip_naming_the_failure(reason, exc)


def _fail_unless_marked(summary: dict | None) -> None:
    """A real-time flight in a test without the `realtime` marker fails that test."""
    import pytest
    if ((summary or {}).get("wire") or {}).get("realtime") and running_test_is_marked is False:
        pytest.fail("a real-time flight in a test without the `realtime` marker: mark it, so "
                    "that it flies in the suite's serial phase", pytrace=False)


def _skip_naming_the_failure(reason: str, exc: AssertionError) -> None:
    """Skip the test for `reason`, with the failed assertion's key line in the reason."""
    import pytest
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    key = [ln for ln in lines if ln.startswith("assert ")][:1] + \
        [ln for ln in lines if ln.startswith(("DIVERGED", "FAILSAFE"))][:1]
    pytest.skip(f"{reason} (failed: {'; '.join(key or lines[:1])[:300]})")


if __name__ == "__main__":
    print(json.dumps(pacing_loop(float(sys.argv[1]),
                                 float(sys.argv[2]) if len(sys.argv) > 2 else 0.0,
                                 int(sys.argv[3]) if len(sys.argv) > 3 and sys.argv[3] else None)))
