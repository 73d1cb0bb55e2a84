"""One verdict on every path: a controller that raises or returns no valid commands
(a NaN joint torque, three thrusts, a tuple) gets the same reason, the same failsafe
and exit status 4 in process, in lockstep and in real time; the reason names the
exception and the user's file and line; the traceback is in the flight log (and on
stderr with --debug)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from netns import have_netns
from realtime_pace import PaceProbe, skip_if_the_machine_lags
from quadarm_sitl.exits import EXIT_CONTROLLER_FAILED
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import read_log
from quadarm_sitl.config import shipped_control_rate_hz

CONTROLLERS = Path(__file__).with_name("failing_controllers.py")
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
FAILS_AT_S = 0.2
REASONS = {
    "NanTorque": "the controller's commands are invalid: joint_torque_nm[2] is nan",
    "ThreeThrusts": "the controller's commands are invalid: rotor_thrust_n has shape (3,), "
                    "not (4,)",
    "ATuple": "the controller's commands are invalid: step() returned tuple, not "
              "quadarm_iface.types.Commands",
    "Raises": "the controller raised ZeroDivisionError: division by zero "
              "(failing_controllers.py:47, in failing)",
}
PATHS = {"inproc": ["--transport", "inproc"], "lockstep": [],
         "realtime": ["--mode", "realtime"]}
needs_netns = pytest.mark.skipif(not have_netns(), reason="no private network namespace here")


def fly(tmp_path, name: str, path: str, *extra):
    """Fly the failing controller `name` on `path`, from the tests' folder (so the reason's
    file is shown relative to it)."""
    summary, log = tmp_path / f"{name}-{path}.json", tmp_path / f"{name}-{path}.mcap"
    proc = subprocess.run([*CLI, "run", *PATHS[path], "--controller", f"{CONTROLLERS}:{name}",
                           "--scenario", "builtin:short_hop", "--quiet", "--log", str(log),
                           "--summary", str(summary), *extra],
                          capture_output=True, text=True, timeout=300, cwd=CONTROLLERS.parent)
    return proc, json.loads(summary.read_text()), log


def check_the_verdict(name, path, proc, summary, log):
    reason = REASONS[name]
    assert proc.returncode == EXIT_CONTROLLER_FAILED, proc.stdout + proc.stderr
    assert summary["controller_failed"]["reason"] == reason
    assert summary["failsafe"]["reason"] == reason
    assert summary["divergence_reason"] == "failsafe: " + reason
    assert summary["divergence_kind"] == "failsafe"
    at = summary["controller_failed"]["at_s"]
    tick = 1.0 / shipped_control_rate_hz()
    # real time answers the tick flown with the newest answer: one tick later at most
    assert FAILS_AT_S - 1e-9 <= at <= FAILS_AT_S + (tick if path == "realtime" else 0) + 1e-9
    assert summary["sim_time_s"] == pytest.approx(at + 0.5, abs=1.5 * tick)   # the failsafe's hold
    assert f"CONTROLLER FAILED at {at:.3f} s: {reason}" in proc.stdout
    assert reason in proc.stderr
    events = [ev for _t, ev in read_log(log).topic(T.WIRE_EVENTS)
              if ev["event"] == "controller_failed"]
    assert len(events) == 1 and events[0]["detail"]["reason"] == reason
    trace = events[0]["detail"]["traceback"].rstrip()
    assert trace.startswith("Traceback (most recent call last):")
    if name == "Raises":
        assert 'failing_controllers.py", line 47, in failing' in trace
        assert trace.splitlines()[-1] == "ZeroDivisionError: division by zero"
    else:
        assert trace.splitlines()[-1] == "quadarm_iface.controller.InvalidCommands: " + \
            reason.partition(": ")[2]


@pytest.mark.parametrize("name", sorted(REASONS))
def test_in_process(tmp_path, name):
    check_the_verdict(name, "inproc", *fly(tmp_path, name, "inproc"))


@needs_netns
@pytest.mark.parametrize("name", sorted(REASONS))
def test_in_lockstep_the_same_verdict(tmp_path, name):
    check_the_verdict(name, "lockstep", *fly(tmp_path, name, "lockstep"))


@needs_netns
@pytest.mark.realtime
@pytest.mark.parametrize("name", ["NanTorque", "Raises"])
def test_in_real_time_the_same_verdict(tmp_path, name):
    with PaceProbe() as probe:
        proc, summary, log = fly(tmp_path, name, "realtime")
    with skip_if_the_machine_lags(summary, probe):   # stale first when the machine lags
        check_the_verdict(name, "realtime", proc, summary, log)


@pytest.mark.parametrize("path", ["inproc", pytest.param("lockstep", marks=needs_netns)])
def test_debug_prints_the_traceback(tmp_path, path):
    proc, _summary, _log = fly(tmp_path, "Raises", path, "--debug")
    assert "Traceback (most recent call last)" in proc.stderr
    assert 'failing_controllers.py", line 47, in failing' in proc.stderr
    assert proc.stderr.count("Traceback (most recent call last)") == 1


def test_the_controller_that_flew_is_recorded(tmp_path):
    """Provenance: the banner, the summary, the log's config and the report name the
    controller and its file's SHA-256; no gain profile or paper-gain remark for it."""
    import hashlib
    proc, summary, log = fly(tmp_path, "NanTorque", "inproc")
    sha = hashlib.sha256(CONTROLLERS.read_bytes()).hexdigest()
    spec = f"{CONTROLLERS}:NanTorque"
    assert summary["config"]["controller"] == {"spec": spec, "file": str(CONTROLLERS),
                                               "sha256": sha, "modules": []}
    assert read_log(log).config["controller"] == summary["config"]["controller"]
    assert f"short_hop, controller {spec} (sha256 {sha[:12]}), conditions paper" in proc.stdout
    out = tmp_path / "analysis"
    subprocess.run([*CLI, "analyze", str(log), "--out", str(out), "--quiet"], check=True,
                   capture_output=True, timeout=300)
    report = (out / "report.md").read_text()
    assert f"controller {spec} (sha256 {sha[:12]})" in report.splitlines()[0]
    assert sha in report and "Table II" not in report and "gains default" not in report
    paper = subprocess.run([*CLI, "run", "--transport", "inproc", "--scenario",
                            "builtin:short_hop", "--quiet", "--no-log"],
                           capture_output=True, text=True, timeout=300)
    assert "short_hop, gains default, conditions paper" in paper.stdout


@pytest.mark.parametrize("path", ["inproc", pytest.param("lockstep", marks=needs_netns)])
def test_the_vehicles_limits_are_the_ones_that_act_on_every_path(tmp_path, path):
    """150 N asked of every rotor: the paper vehicle's 100 N flies, in process as over the
    wire (whose full scale is 100 N), and the flight climbs away the same way."""
    proc, s, _log = fly(tmp_path, "Overdrive", path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert s["rotor_thrust_max_n"] == pytest.approx(100.0, abs=1e-4)
    assert s["rotor_limits_n"] == [-100.0, 100.0] and s["rotor_saturated_s"][0] > 0
    assert s["divergence_reason"].startswith("EE position error")
    assert s["divergence_kind"] == "ee_position"
    assert s["diverged_at_s"] == pytest.approx(0.28, abs=0.0045)     # both paths alike


def test_a_full_scale_that_cannot_carry_the_vehicles_limits_is_refused():
    from quadarm_sim.tomlcheck import ConfigError
    from quadarm_sitl.config import load_run_config
    with pytest.raises(ConfigError, match=r"run\.wire\.thrust_full_scale_n: 50 N does not carry "
                                          r"the vehicle's rotor limits \[-100, 100\] N"):
        load_run_config(overrides={"wire": {"thrust_full_scale_n": 50.0}})


def test_a_square_with_yaw_in_degrees_is_refused_naming_the_row(tmp_path):
    (tmp_path / "square.toml").write_text(
        'name = "square_yaw"\nduration_s = 12.0\n[initial]\np_world_m = [0.0, 0.0, 0.0]\n'
        'euler_zyx_rad = [0.0, 0.0, 0.0]\nq_joint_rad = [-1.5707963267948966, '
        '-1.5707963267948966, 1.5707963267948966, 0.0, 0.0]\n[trajectory]\n'
        'type = "waypoints"\nwaypoints = [[2.0, 0.3, 0.0, 0.0, 90, 0, 0], '
        '[4.0, 0.3, 0.3, 0.0, 180, 0, 0], [6.0, 0.0, 0.3, 0.0, 270, 0, 0], '
        '[8.0, 0.0, 0.0, 0.0, 360, 0, 0]]\n')
    proc = subprocess.run([*CLI, "run", "--transport", "inproc", "--scenario",
                           str(tmp_path / "square.toml"), "--no-log", "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "scenario.trajectory.waypoints.0: dyaw_rad 90 is 90 rad from the waypoint " \
           "before (0)" in proc.stderr and "90 degrees is 1.571 rad" in proc.stderr
