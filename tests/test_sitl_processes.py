"""The simulator and the controller as real processes in a private network namespace:
peers that die, a ground station on the simulator's second output, two SITL pairs side
by side, real time, Ctrl-C. Nothing here may leave a process behind."""

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest

from netns import have_netns, run_job
from realtime_pace import PaceProbe, skip_if_the_machine_lags
from quadarm_iface.ned import NedConversion
from quadarm_sitl.config import shipped_control_rate_hz

pytestmark = pytest.mark.skipif(not have_netns(), reason="cannot make a private network "
                                "namespace here (unshare -rn, ip)")

TICK_S = 1.0 / shipped_control_rate_hz()


@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_killing_the_controller_engages_the_failsafe(mode):
    with PaceProbe() as probe:              # real time: did the machine keep the pace?
        r = run_job("kill_controller", mode)
    with skip_if_the_machine_lags(r["summary"], probe):
        assert r["controller"]["rc"] == -signal.SIGKILL
        assert not r["sim"]["hung"] and r["sim"]["rc"] == 1          # not a stable flight
        s = r["summary"]
        fs = s["failsafe"]
        # lockstep: the simulator knows the process ended (no tick flies without its
        # answer while it lives); real time: the commands went stale
        assert fs is not None and fs["reason"] == (
            f"the controller is lost: its process (pid {r['controller']['pid']}) has ended"
            if mode == "lockstep" else "controller commands stale")
        # noticed within 100 ms: sim time in lockstep, wall time in real time
        assert fs["commands_age_s"] <= 0.100
        assert fs["engaged_at_s"] >= r["seen_ms"] / 1000.0 - 0.1
        assert s["wire"]["lockstep"]["failsafe_ticks"] > 0
        assert s["sim_time_s"] == pytest.approx(fs["engaged_at_s"] + 0.5, abs=2 * TICK_S)
        assert s["diverged_at_s"] == fs["engaged_at_s"] and s["stable"] is False


def test_killing_the_simulator_ends_the_controller_with_a_message():
    r = run_job("kill_simulator", "lockstep")
    ctl = r["controller"]
    assert not ctl["hung"] and ctl["rc"] == 3
    assert "simulator has been silent" in ctl["stderr"]
    assert r["controller_exit_after_kill_s"] < 5.0


@pytest.mark.realtime
def test_ground_station_sees_heartbeat_attitude_and_position_at_the_documented_rates():
    with PaceProbe() as probe:
        r = run_job("gcs", "realtime")
    with skip_if_the_machine_lags(r["summary"], probe):
        assert r["sim"]["rc"] == 0 and r["controller"]["rc"] == 0
        assert r["mavlink_version"] == "2.0"
        msgs = r["messages"]
        counts = Counter(m["type"] for m in msgs)
        duration_s = 4.0                      # the short_hop scenario
        # 1 Hz of sim time (t = 0, 1, 2, 3 s), and by wall time where a second passed
        # without one (the wait before tick 0)
        gcs = r["summary"]["wire"]["simulator"]["ground_station"]
        assert counts["HEARTBEAT"] == 4 + gcs["heartbeats_by_wall_time"]
        assert counts["ATTITUDE"] == counts["LOCAL_POSITION_NED"] == 25 * duration_s
        assert {tuple(m["src"]) for m in msgs} == {(1, 1)}
        for kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
            ms = [m for m in msgs if m["type"] == kind]
            assert set(np.diff([m["time_boot_ms"] for m in ms])) == {40}
            wall = np.array([m["wall"] for m in ms])
            assert (len(wall) - 1) / (wall[-1] - wall[0]) == pytest.approx(25.0, rel=0.02)
        # the values are the sim's ground truth in NED, within the sensor noise
        vehicle = np.load(r["trace"])["vehicle"]
        ned = NedConversion("enu")
        for m in msgs:
            if m["type"] not in ("ATTITUDE", "LOCAL_POSITION_NED"):
                continue
            row = vehicle[round(m["time_boot_ms"] / 1000 / TICK_S)]
            assert row[0] == pytest.approx(m["time_boot_ms"] / 1000)
            if m["type"] == "ATTITUDE":
                truth = ned.euler_to_ned(row[4:7])           # [yaw, pitch, roll] in NED
                got = np.array([m["yaw"], m["pitch"], m["roll"]])
                assert np.max(np.abs(got - truth)) < 1e-3 + 6 * 1e-3
            else:
                truth = ned.position_to_ned(row[1:4])
                got = np.array([m["x"], m["y"], m["z"]])
                assert np.max(np.abs(got - truth)) < 1e-3 + 6 * 5e-3


def test_two_instances_side_by_side_do_not_hear_each_other():
    r = run_job("instances", "lockstep", timeout=600)
    for name, run in r["runs"].items():
        assert run["rc"] == 0, (name, run["stderr"])
    s = r["summaries"]
    for key in ("ee_pos_err_max_m", "ee_rot_err_max_rad", "ee_pos_err_final_m",
                "rotor_thrust_max_n", "joint_torque_max_nm"):
        assert s["i0"][key] == s["i1"][key] == s["solo"][key], key
    for name in ("i0", "i1"):
        w = s[name]["wire"]
        for stream in ("mavlink_sim_to_controller", "mavlink_controller_to_sim",
                       "can_joint_state", "can_joint_torque"):
            assert w[stream]["dropped"] == 0 and w[stream]["malformed"] == 0, (name, stream)
        assert w["mavlink_controller_to_sim"]["unexpected_sender"] == 0
        assert w["lockstep"]["ticks"] == 1000


@pytest.mark.realtime
def test_realtime_flight_of_the_paper_task(tmp_path):
    out = tmp_path / "rt.json"
    with PaceProbe() as probe:
        proc = subprocess.run([sys.executable, "-m", "quadarm_sitl.cli", "run", "--mode",
                               "realtime", "--quiet", "--summary", str(out)],
                              capture_output=True, text=True, timeout=300)
    s = json.loads(out.read_text()) if out.exists() else None
    with skip_if_the_machine_lags(s, probe):
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert s["stable"] and s["mode"] == "realtime" and s["failsafe"] is None
        assert s["wall_time_s"] == pytest.approx(36.0, rel=0.05)
        w = s["wire"]
        rates = w["controller"]["rates_hz"] | w["realtime"]["rates_hz"]
        assert rates["pose"] == pytest.approx(25.0, rel=0.02)
        assert rates["joint_state"] == pytest.approx(250.0, rel=0.02)
        assert rates["actuator_controls"] == pytest.approx(250.0, rel=0.02)
        assert rates["joint_torque"] == pytest.approx(250.0, rel=0.02)
        assert w["realtime"]["tick_period_ms"]["p50"] == pytest.approx(4.0, rel=0.02)
        # cpu_affinity = "off" (the default): the kernel places both processes
        assert w["cpus"] == {"simulator": None, "controller": None}
        # answers that miss their window are used a tick late: larger errors
        assert s["ee_pos_err_max_m"] <= 0.08 and s["ee_rot_err_max_rad"] <= 0.07


def test_ctrl_c_ends_both_processes_and_keeps_the_summary(tmp_path):
    out = tmp_path / "int.json"
    proc = subprocess.Popen([sys.executable, "-m", "quadarm_sitl.cli", "run", "--quiet",
                             "--summary", str(out)], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)
    os.killpg(proc.pid, signal.SIGINT)          # what a terminal's Ctrl-C does
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    assert "INTERRUPTED (SIGINT)" in stdout
    s = json.loads(out.read_text())
    assert s["interrupted"]["signal"] == "SIGINT" and 0 < s["sim_time_s"] < 36
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)                  # nothing of the group is left


def _group_members(pgid: int) -> list[int]:
    """The live (not zombie) processes of a process group, read from /proc/<pid>/stat."""
    members = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":     # state, ppid, pgrp, ...
            members.append(int(entry.name))
    return members


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killing_the_run_ends_the_pair_at_once_and_finalises_the_log(tmp_path, sig):
    # The pair runs in its namespace under `unshare`. kill -9 of the top `run`: the parent
    # death signal (SIGTERM) reaches the inner `run`; `kill`: the top passes SIGTERM on.
    # The inner run must end both processes at the next tick, not wait for them for
    # 5 s + 5 s (or 10 s). The whole tree shares the top's process group.
    from mcap.reader import make_reader
    log, out = tmp_path / "killed.mcap", tmp_path / "s.json"
    proc = subprocess.Popen([sys.executable, "-m", "quadarm_sitl.cli", "run", "--scenario",
                             "builtin:paper_helix", "--log", str(log), "--quiet",
                             "--summary", str(out)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 120
        size = 0
        while not (log.exists() and (size := log.stat().st_size) > 300_000):
            assert time.monotonic() < end and proc.poll() is None, "the flight did not start"
            time.sleep(0.05)
        assert len(_group_members(proc.pid)) >= 4        # run, inner run, sim, controller
        proc.send_signal(sig)
        killed = time.monotonic()
        while _group_members(proc.pid) and time.monotonic() - killed < 30:
            time.sleep(0.02)
        gone_after_s = time.monotonic() - killed
        print(f"pair ended {gone_after_s:.2f} s after {sig.name} of the run (log at {size} B)")
        assert proc.wait(10) == (-signal.SIGKILL if sig == signal.SIGKILL else 130)
        assert not _group_members(proc.pid), "the pair outlived the kill by 30 s"
        assert gone_after_s < 5.0, f"the pair flew on for {gone_after_s:.1f} s after {sig.name}"
        with open(log, "rb") as f:
            assert make_reader(f).get_summary() is not None       # finalised, indexed
        s = json.loads(out.read_text())           # the inner run still wrote the summary
        assert s["interrupted"]["signal"] == "SIGTERM" and 0 < s["sim_time_s"] < 36
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)       # our own group, whatever is left
        except ProcessLookupError:
            pass
        proc.wait(10)
        _reap_adopted(proc.pid)


def _reap_adopted(pgid: int) -> None:
    """Reap the exited members of our own group that pytest (a child subreaper, see
    conftest.py) adopted when their parent was killed: `unshare` and the inner run."""
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat") as f:
                state, ppid, pgrp = f.read().rsplit(")", 1)[1].split()[:3]
        except (OSError, ValueError):
            continue
        if state == "Z" and int(ppid) == os.getpid() and int(pgrp) == pgid:
            try:
                os.waitpid(int(entry.name), os.WNOHANG)
            except ChildProcessError:
                pass
