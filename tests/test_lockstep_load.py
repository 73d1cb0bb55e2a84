"""Lockstep is lockstep under any load (SPEC.md, "Lockstep"): while the controller lives,
no tick is flown without its answer, so a flight is bit for bit the flight alone, however
busy the machine, however long the controller is away; a controller is given up only when
its process has ended or after `lockstep_lost_after_s` without an answer."""

import json
import subprocess
import sys

import numpy as np
import pytest

from identity import assert_same_summary
from netns import have_netns, run_job

pytestmark = pytest.mark.skipif(not have_netns(), reason="no private network namespace here")

SHORT = ["--scenario", "builtin:short_hop"]
HOG = "while True: pass"
# what the summary of `sim` alone does not share with that of `run` (the sections `run`
# merges in of the controller's report and its own command line)
MERGED_BY_RUN = ("wire", "config", "faults", "mode")


def _run(tmp_path, name: str) -> list[str]:
    return [sys.executable, "-m", "quadarm_sitl.cli", "run", "--quiet", "--no-log", *SHORT,
            "--summary", str(tmp_path / f"{name}.json"), "--trace", str(tmp_path / f"{name}.npz")]


def _flight(tmp_path, name: str) -> tuple[dict, dict]:
    summary = json.loads((tmp_path / f"{name}.json").read_text())
    trace = np.load(tmp_path / f"{name}.npz")
    return summary, {k: trace[k] for k in ("ee", "vehicle")}


def _assert_same_flight(a, b, apart: tuple[str, ...] = ()) -> None:
    (sa, ta), (sb, tb) = a, b
    assert_same_summary(sa, sb, apart)
    assert set(ta) == set(tb)
    for body in ta:
        assert np.array_equal(ta[body], tb[body]), body


def test_eight_pairs_beside_cpu_hogs_fly_bit_for_bit_the_flight_alone(tmp_path):
    """8 lockstep pairs at once (each `run` in its own network namespace) and a busy loop
    per core, on this machine's cores: every flight equals the one flown alone."""
    subprocess.run(_run(tmp_path, "alone"), check=True, timeout=300)
    alone = _flight(tmp_path, "alone")
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(2)]
    try:
        pairs = [subprocess.Popen(_run(tmp_path, f"pair{i}"), stderr=subprocess.PIPE,
                                  text=True) for i in range(8)]
        for p in pairs:
            _out, err = p.communicate(timeout=600)
            assert p.returncode == 0, err
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    for i in range(8):
        _assert_same_flight(_flight(tmp_path, f"pair{i}"), alone)


def test_a_controller_stopped_within_lockstep_lost_after_s_changes_nothing(tmp_path):
    """Stopped (SIGSTOP) for 3 s of wall time, some 60 re-sends of 50 ms and longer than
    the controller's 2 s peer timeout (which the re-sends keep fed), within the 30 s of
    lockstep_lost_after_s: the simulator re-sends and waits, and the flight is the flight
    alone."""
    r = run_job("paused_controller_lockstep", "lockstep", "3.0", "30.0", timeout=300)
    assert r["sim"]["rc"] == 0 and r["controller"]["rc"] == 0, r
    s = r["summary"]
    assert s["stable"] and s["failsafe"] is None
    assert s["wire"]["lockstep"]["stalls"] >= 1 and s["wire"]["lockstep"]["missed"] == 0
    assert s["wire"]["lockstep"]["resends"] >= 3.0 / 0.05 - 5      # one every 50 ms
    subprocess.run([*_run(tmp_path, "alone")], check=True, timeout=300)
    trace = np.load(r["trace"])
    _assert_same_flight((s, {k: trace[k] for k in ("ee", "vehicle")}), _flight(tmp_path, "alone"),
                        apart=MERGED_BY_RUN)


def test_a_controller_silent_past_lockstep_lost_after_s_ends_the_run_with_the_reason():
    r = run_job("paused_controller_lockstep", "lockstep", "3.0", "1.0", timeout=300)
    s = r["summary"]
    assert r["sim"]["rc"] == 1 and not s["stable"]
    reason = s["failsafe"]["reason"]
    assert reason.startswith("the controller is lost: no answer from it for 1.0 s of wall "
                             "time (lockstep_lost_after_s = 1 s)"), reason
    assert s["divergence_reason"] == "failsafe: " + reason
    assert s["wire"]["lockstep"]["missed"] > 0
