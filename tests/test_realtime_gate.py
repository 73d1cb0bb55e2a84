"""The real-time tests' one gate (tests/realtime_pace.py), fed measurements on both sides
of each of its thresholds: a failed assertion becomes a skip only when the flight fell
behind and a bare pacing loop missed its pace too; otherwise it stands. And the loops
themselves count a late tick."""

import time

import pytest

import realtime_pace as rp

TICKS = 10_000                      # a flight's ticks: the lag threshold is 10 of them
AT_LAG = round(TICKS * rp.FLIGHT_LAG_PCT / 100)


def realtime_summary(deadline_miss_pct=0.0, skipped=0, unanswered=0, steps=TICKS,
                     cpus=(None, None)) -> dict:
    """A merged real-time summary with the three counts the gate reads of the flight (the
    controller's `steps` of the simulator's TICKS), and the CPUs the two processes ran on."""
    return {"wire": {"realtime": {"deadline_miss_pct": deadline_miss_pct,
                                  "deadline_misses": round(deadline_miss_pct * TICKS / 100)},
                     "controller": {"steps": steps, "skipped_ticks": skipped},
                     "lockstep": {"ticks": TICKS, "missed": unanswered},
                     "cpus": dict(zip(("simulator", "controller"), cpus))}}


def loop(miss_pct: float, ticks: int = TICKS) -> dict:
    return {"cpu": None, "ticks": ticks, "misses": round(miss_pct * ticks / 100),
            "miss_pct": miss_pct, "max_late_ms": 9.0}


class Beside:                       # what PaceProbe leaves: the loop beside the flight
    def __init__(self, miss_pct: float) -> None:
        self.result = loop(miss_pct)


JUST_OVER = 1e-6                    # a reading just past a threshold


@pytest.fixture(autouse=True)
def as_a_test_marked_realtime(monkeypatch):
    """The gate's own tests stand for real-time tests (marked), but for the one that says
    otherwise."""
    monkeypatch.setattr(rp, "running_test_is_marked", True)


# -- the flight: did it fall behind? ----------------------------------------------------

@pytest.mark.parametrize("counts, what", [
    ({"deadline_miss_pct": rp.FLIGHT_LAG_PCT + JUST_OVER}, "the simulator missed"),
    ({"skipped": AT_LAG + 1}, "the controller fell behind and skipped 11 of 10000"),
    ({"unanswered": AT_LAG + 1}, "11 of 10000 ticks had no new answer in the reply window"),
])
def test_each_count_just_over_its_threshold_is_a_lag(counts, what):
    assert what in rp.flight_lag(realtime_summary(**counts))


@pytest.mark.parametrize("counts", [
    {"deadline_miss_pct": rp.FLIGHT_LAG_PCT}, {"skipped": AT_LAG}, {"unanswered": AT_LAG},
    {},
])
def test_each_count_at_its_threshold_is_no_lag(counts):
    assert rp.flight_lag(realtime_summary(**counts)) is None


def test_a_flight_that_is_not_real_time_or_left_no_summary_is_no_lag():
    lockstep = realtime_summary(deadline_miss_pct=50.0, skipped=5000, unanswered=5000)
    del lockstep["wire"]["realtime"]
    assert rp.flight_lag(lockstep) is None
    assert rp.flight_lag(None) is None and rp.flight_lag({}) is None


def test_skipped_ticks_are_counted_of_the_steps_and_unanswered_ones_of_the_ticks():
    """6 skipped of 5000 steps is 0.12 %, a lag; 6 unanswered of 10000 ticks 0.06 %, none:
    a gate that divided either count by the other's whole would say otherwise."""
    lag = rp.flight_lag(realtime_summary(skipped=6, unanswered=6, steps=5000))
    assert lag == "the controller fell behind and skipped 6 of 5000 ticks (0.12 %)"
    lag = rp.flight_lag(realtime_summary(unanswered=AT_LAG + 1, steps=TICKS // 2))
    assert lag == "11 of 10000 ticks had no new answer in the reply window (0.11 %)"


def test_every_lag_of_the_flight_is_named():
    lag = rp.flight_lag(realtime_summary(2.0, AT_LAG + 1, AT_LAG + 1))
    assert lag == ("the simulator missed 200 deadlines (2.00 % of its ticks) and the "
                   "controller fell behind and skipped 11 of 10000 ticks (0.11 %) and 11 "
                   "of 10000 ticks had no new answer in the reply window (0.11 %)")


# -- the machine: did a bare loop miss its pace? -----------------------------------------

@pytest.mark.parametrize("beside, after, missed", [
    (rp.BESIDE_MISS_PCT, rp.AFTER_MISS_PCT, False),
    (rp.BESIDE_MISS_PCT + JUST_OVER, 0.0, True),
    (0.0, rp.AFTER_MISS_PCT + JUST_OVER, True),
    (0.0, 0.0, False),
])
def test_a_bare_loop_over_its_threshold_is_the_machine_missing_its_pace(beside, after, missed):
    assert rp.machine_missed_its_pace(loop(beside), loop(after)) is missed


def test_the_verdict_needs_both_the_flight_behind_and_a_loop_that_missed():
    lag = rp.flight_lag(realtime_summary(skipped=AT_LAG + 1))
    assert rp.lag_reason(None, loop(50.0), loop(50.0)) is None       # the flight kept up
    assert rp.lag_reason(lag, loop(rp.BESIDE_MISS_PCT), loop(rp.AFTER_MISS_PCT)) is None
    reason = rp.lag_reason(lag, loop(0.0), loop(rp.AFTER_MISS_PCT + 0.5))
    assert reason.startswith(rp.MISSED_PACE + ": in the flight the controller fell behind")
    assert "0 of 10000 ticks (0.00 %, limit 0.1 %)" in reason         # the loop beside
    assert "150 of 10000 (1.5 %, limit 1 %, on CPU None)" in reason   # the loops after


# -- the gate around a test's assertions --------------------------------------------------

def through_the_gate(summary: dict, beside: float, check) -> BaseException | None:
    """What `check()` raises inside the gate (a skip included: never caught by pytest here,
    so that a skip where a failure should stand fails this test)."""
    try:
        with rp.skip_if_the_machine_lags(summary, Beside(beside)):
            check()
    except (Exception, pytest.skip.Exception, pytest.fail.Exception) as exc:
        return exc
    return None


def fails():
    assert 0.083 <= 0.08


def test_assertions_that_hold_pass_whatever_the_machine():
    assert through_the_gate(realtime_summary(unanswered=TICKS), 100.0, lambda: None) is None


def test_a_failure_in_a_flight_that_kept_its_schedule_stands_on_a_lagging_machine():
    raised = through_the_gate(realtime_summary(unanswered=AT_LAG), 100.0, fails)
    assert type(raised) is AssertionError and "0.083 <= 0.08" in str(raised)


def test_a_failure_in_a_flight_behind_on_a_machine_that_missed_its_pace_is_a_skip():
    raised = through_the_gate(realtime_summary(unanswered=AT_LAG + 1),
                              rp.BESIDE_MISS_PCT + 0.01, fails)
    assert isinstance(raised, pytest.skip.Exception)
    reason = str(raised)
    assert reason.startswith(rp.MISSED_PACE + ": in the flight 11 of 10000 ticks had no new")
    assert "beside it missed 11 of 10000 ticks (0.11 %" in reason
    assert "right after it" in reason and reason.endswith("(failed: assert 0.083 <= 0.08)")


@pytest.fixture
def loops_after(monkeypatch):
    """The loops right after the flight, as measured on a machine whose answer is known:
    `loops_after.miss_pct` is what they missed; `loops_after.cpus` the CPUs they ran on."""
    class After:
        miss_pct, cpus = 0.0, None

        def __call__(self, cpus):
            self.cpus = cpus
            return loop(self.miss_pct)
    after = After()
    monkeypatch.setattr(rp, "after_flight_probe", after)
    return after


def test_a_failure_in_a_flight_behind_on_a_machine_that_kept_its_pace_stands(loops_after):
    """The flight fell behind, but the bare loops beside it and after it kept the pace
    (each at its limit): the lateness is the code's, and the failure stands."""
    loops_after.miss_pct = rp.AFTER_MISS_PCT
    raised = through_the_gate(realtime_summary(skipped=TICKS // 2, cpus=(0, 1)),
                              rp.BESIDE_MISS_PCT, fails)
    assert type(raised) is AssertionError and "0.083 <= 0.08" in str(raised)
    assert loops_after.cpus == [0, 1]                 # on the flight's own CPUs


def test_a_failure_in_a_flight_behind_is_a_skip_when_the_loops_after_it_missed(loops_after):
    loops_after.miss_pct = rp.AFTER_MISS_PCT + JUST_OVER
    raised = through_the_gate(realtime_summary(skipped=TICKS // 2, cpus=(0, 1)), 0.0, fails)
    assert isinstance(raised, pytest.skip.Exception), raised
    assert "the controller fell behind and skipped 5000 of 10000 ticks" in str(raised)


def test_a_failure_in_a_flight_that_kept_its_schedule_runs_no_loops_after_it(loops_after):
    raised = through_the_gate(realtime_summary(unanswered=AT_LAG), 100.0, fails)
    assert type(raised) is AssertionError and loops_after.cpus is None


def test_an_error_that_is_no_failed_assertion_is_never_excused():
    def raises():
        raise KeyError("failsafe")
    assert type(through_the_gate(realtime_summary(unanswered=TICKS), 100.0, raises)) is KeyError


def test_a_real_time_flight_in_a_test_without_the_marker_fails(monkeypatch):
    monkeypatch.setattr(rp, "running_test_is_marked", False)
    raised = through_the_gate(realtime_summary(), 0.0, lambda: None)
    assert isinstance(raised, pytest.fail.Exception) and "`realtime` marker" in str(raised)
    lockstep = realtime_summary()
    del lockstep["wire"]["realtime"]
    assert through_the_gate(lockstep, 0.0, lambda: None) is None
    assert through_the_gate(None, 0.0, lambda: None) is None


# -- the bare loops ----------------------------------------------------------------------

def test_a_loop_whose_work_outlasts_its_period_misses_every_tick_after_the_first_few():
    # 6 ms of work a 4 ms tick: tick n starts >= 2n ms late, past a period from n = 3
    r = rp._result(rp._loop(0.2, work_s=0.006), timeout_s=60)       # a process of its own
    assert r["ticks"] == 50 and r["misses"] >= r["ticks"] - 3 and r["max_late_ms"] > 90


def test_the_probe_beside_a_flight_counts_one_tick_a_period_of_its_life():
    """Its loop lives within the `with` block (its process started at the entry, stopped
    at the exit): at most one tick a period of that time, and at least one."""
    t0 = time.perf_counter()
    with rp.PaceProbe() as probe:
        time.sleep(2.0)
    lived_s = time.perf_counter() - t0
    assert probe.result is not None
    assert 1 <= probe.result["ticks"] <= lived_s / rp.PERIOD_S + 1, (probe.result, lived_s)


# -- the deadline-miss rule (quadarm_sitl.wire.pacing), which the loops and the simulator share

def test_a_tick_one_period_late_is_on_time_and_one_later_still_is_missed():
    from quadarm_sitl.wire.pacing import deadline_misses
    period = 0.004
    origin = 100.0
    starts = [origin, origin + 2 * period - 1e-9, origin + 3 * period + 1e-6, origin + 3 * period]
    assert deadline_misses(starts, origin, period) == (1, 25.0)       # only the third
    assert deadline_misses([], 0.0, period) == (0, 0.0)


def test_the_bare_loops_and_the_bench_count_misses_by_the_packages_rule(monkeypatch):
    """Every tick counted missed when the rule says so: the gate's loop and the bench's
    baseline take the rule from quadarm_sitl.wire.pacing, not a copy of it."""
    import numpy as np
    from quadarm_sitl.bench import baselines
    from quadarm_sitl.wire import pacing
    monkeypatch.setattr(pacing, "missed", lambda lateness, _period: np.ones(len(lateness), bool))
    loop = rp.pacing_loop(0.02)
    assert loop["ticks"] == 5 and loop["misses"] == 5 and loop["miss_pct"] == 100.0
    assert baselines.pacing_loop(0.02, rp.PERIOD_S)["deadline_miss_pct"] == 100.0
