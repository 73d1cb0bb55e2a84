"""`quadarm-sitl conformance`: our controller passes every rule (docs/conformance.md). The
deliberately broken controllers are tests/test_conformance_broken.py."""

from __future__ import annotations

import json

import pytest
from realtime_pace import PaceProbe, skip_if_the_machine_lags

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
    case = tmp_path / "cases" / "realtime" / "summary.json"
    summary = json.loads(case.read_text()) if case.exists() else None
    with skip_if_the_machine_lags(summary, probe):
        assert results == {"realtime": "PASS"}, proc.stdout + proc.stderr
    assert proc.returncode == 0
