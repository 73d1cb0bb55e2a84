"""`quadarm-sitl conformance`: our controller passes every rule (docs/conformance.md). The
deliberately broken controllers are tests/test_conformance_broken.py."""

from __future__ import annotations

import json

import pytest
from realtime_pace import (AFTER_MISS_PCT, BESIDE_MISS_PCT, PaceProbe, after_flight_probe,
                           cold_machine, cold_reason, flight_cpus)

from conformance_run import OURS, conformance


def test_our_controller_passes_every_lockstep_rule(tmp_path):
    proc, table, results = conformance(tmp_path, OURS)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert results == {r: "PASS" for r in ("heartbeat", "answer_tick", "lockstep", "end_of_run",
                                           "resend", "loss", "late_start", "lost_peer")}
    assert table["passed"]
    assert "8 of 8 rules pass" in proc.stdout
    rows = {r["rule"]: r for r in table["rules"]}
    assert "exit status 3" in rows["lost_peer"]["did"]
    assert "equals the loss-free one" in rows["loss"]["did"]


@pytest.mark.realtime
def test_our_controller_passes_the_realtime_rule(tmp_path):
    with PaceProbe() as probe:
        proc, table, results = conformance(tmp_path, OURS, "--mode", "realtime",
                                           "--workdir", str(tmp_path / "cases"))
    if results["realtime"] == "FAIL":
        # the gate of the real-time tests (tests/realtime_pace.py): a bare pacing loop
        # beside the flight, and one with 1 ms of work a tick on each of the flight's CPUs
        # after it; when either misses too, the machine lagged
        summary = json.loads((tmp_path / "cases" / "realtime" / "summary.json").read_text())
        beside = probe.result or {"miss_pct": 0.0}
        after = after_flight_probe(flight_cpus(summary))
        if beside["miss_pct"] > BESIDE_MISS_PCT or after["miss_pct"] > AFTER_MISS_PCT:
            pytest.skip(f"this machine did not keep a 250 Hz pace: a bare loop beside the "
                        f"flight missed {beside['miss_pct']:.2f} %, one with work after it "
                        f"{after['miss_pct']:.1f} % on CPU {after['cpu']} "
                        f"({table['rules'][0]['did']})")
        cold, measured = cold_machine()               # the third gate: the reply window
        if cold:
            pytest.skip(f"{cold_reason(measured)} ({table['rules'][0]['did']})")
        assert results == {"realtime": "PASS"}, f"(not the machine: {measured})\n" + \
            proc.stdout + proc.stderr
    assert results == {"realtime": "PASS"}, proc.stdout + proc.stderr
    assert proc.returncode == 0
