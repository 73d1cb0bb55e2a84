"""`quadarm-sitl conformance`: our controller passes every rule; each deliberately broken
controller (tests/broken_controllers.py) fails exactly the rule it breaks, named in the
table (docs/conformance.md). About 2 minutes in all (the controller without HEARTBEAT
makes the simulator wait its 10 s discovery time-out in each of the 5 cases)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from realtime_pace import AFTER_MISS_PCT, after_flight_probe, flight_cpus

HERE = Path(__file__).parent
OPTIONS = ["--can-interface", "udp_multicast", "--scenario", "builtin:short_hop"]
OURS = [sys.executable, "-m", "quadarm_sitl.cli", "controller", *OPTIONS, "--mode", "{mode}"]


def conformance(tmp_path: Path, command: list[str], *options: str, timeout: float = 300):
    out = tmp_path / "table.json"
    proc = subprocess.run([sys.executable, "-m", "quadarm_sitl.cli", "conformance", *options,
                           "--json", str(out), "--", *command],
                          capture_output=True, text=True, timeout=timeout)
    table = json.loads(out.read_text()) if out.exists() else None
    assert table is not None, proc.stdout + proc.stderr
    results = {r["rule"]: r["result"] for r in table["rules"]}
    return proc, table, results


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
    proc, table, results = conformance(tmp_path, OURS, "--mode", "realtime",
                                       "--workdir", str(tmp_path / "cases"))
    if results["realtime"] == "FAIL":
        # the gate of the real-time tests (tests/realtime_pace.py): a loop with 1 ms of
        # work a tick on each of the flight's CPUs; when it misses too, the machine lags
        summary = json.loads((tmp_path / "cases" / "realtime" / "summary.json").read_text())
        after = after_flight_probe(flight_cpus(summary))
        if after["miss_pct"] > AFTER_MISS_PCT:
            pytest.skip(f"this machine did not keep a 250 Hz pace: a pacing loop missed "
                        f"{after['miss_pct']:.1f} % on CPU {after['cpu']} "
                        f"({table['rules'][0]['did']})")
    assert results == {"realtime": "PASS"}, proc.stdout + proc.stderr
    assert proc.returncode == 0


@pytest.mark.parametrize("kind, broken", [
    ("late_tick", "answer_tick"),
    ("counts_resent_poses", "resend"),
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
    # what the rule broken brings down is not judged (SKIP), everything else passes
    assert all(results[r] in ("PASS", "SKIP") for r in results if r != broken)
    if broken != "answer_tick":      # a controller given up is not judged on EndOfRun
        assert results["end_of_run"] == "PASS"
