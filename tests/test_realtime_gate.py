"""The real-time tests' third gate (tests/realtime_pace.py): a failed assertion that the
reply window decides becomes a skip only on a machine the cold-step probe names, and
stands otherwise with the probe's measurements in its message; the probe itself runs."""

import pytest

import realtime_pace as rp


class _Probe:           # a bare loop beside the flight that kept the pace
    result = {"ticks": 100, "misses": 0, "miss_pct": 0.0, "max_late_ms": 0.0}


def test_a_machine_the_probe_names_turns_the_failure_into_a_skip(monkeypatch):
    monkeypatch.setattr(rp, "cold_machine", lambda: (True, "the step took 0.80 ms"))
    with pytest.raises(pytest.skip.Exception, match="far slower .* 0.80 ms .* 0.083"):
        with rp.skip_if_the_reply_window_cannot_judge({}, _Probe()):
            assert 0.083 <= 0.08


def test_on_any_other_machine_the_failure_stands_with_the_measurements(monkeypatch):
    monkeypatch.setattr(rp, "cold_machine", lambda: (False, "the step took 0.30 ms"))
    with pytest.raises(AssertionError, match="not the machine: the step took 0.30 ms"):
        with rp.skip_if_the_reply_window_cannot_judge({}, _Probe()):
            assert 0.083 <= 0.08


def test_the_cold_step_probe_times_both_ways():
    r = rp.cold_step_probe(ticks=60)
    assert r["hot_ms"] > 0 and r["cold_ms"] > 0
    assert r["ratio"] == pytest.approx(r["cold_ms"] / r["hot_ms"])
