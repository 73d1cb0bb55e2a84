"""`quadarm-sitl conformance`: each deliberately broken controller
(tests/broken_controllers.py) fails exactly the rule it breaks, named in the table
(docs/conformance.md). About 2.5 minutes in all (the controller without HEARTBEAT makes the
simulator wait out its discovery time-out, 5 s here, in each of the 8 cases)."""

from __future__ import annotations

import re
import sys

import pytest

from conformance_run import HERE, OPTIONS, conformance


@pytest.mark.parametrize("kind, broken", [
    ("late_tick", "answer_tick"),
    ("counts_resent_poses", "resend"),
    ("recounts_before_answer", "resend"),
    ("no_heartbeat", "heartbeat"),
])
def test_a_broken_controller_fails_exactly_the_rule_it_breaks(tmp_path, kind, broken):
    command = [sys.executable, str(HERE / "broken_controllers.py"), kind, *OPTIONS]
    # no HEARTBEAT ever: every case waits out the discovery time-out (10 s by default)
    extra = ["--discovery-timeout-s", "5"] if kind == "no_heartbeat" else []
    proc, table, results = conformance(tmp_path, command, *extra)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    failed = [rule for rule, result in results.items() if result == "FAIL"]
    assert failed == [broken], proc.stdout
    assert f"FAILED: {broken}" in proc.stdout
    did = next(r["did"] for r in table["rules"] if r["rule"] == broken)
    if broken == "resend":           # the tick it stalled on, and why
        assert re.search(r"tick \d+ \((a|no) pose tick\) was re-sent \d+ times", did), did
        assert "a re-sent or duplicated pose sample (the same time_boot_ms)" in did, did
    # what the rule broken brings down is not judged (SKIP), everything else passes
    assert all(results[r] in ("PASS", "SKIP") for r in results if r != broken)
    if broken != "answer_tick":      # a controller given up is not judged on EndOfRun
        assert results["end_of_run"] == "PASS"
