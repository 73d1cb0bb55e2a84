"""Faults on the wire and in the sensors, end to end: `quadarm-sitl run` with --fault,
two real processes over UDP and the udp_multicast joint bus in a private namespace."""

import json
import re
import subprocess
import sys

import pytest

from netns import have_netns
from realtime_pace import PaceProbe, skip_if_the_machine_lags

pytestmark = pytest.mark.skipif(not have_netns(), reason="no private network namespace here")

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
FAST_RESEND = "[wire]\nlockstep_timeout_s = 0.005\n"     # re-send after 5 ms (answers take ~1 ms)


def _start(tmp_path, name, *args, config=FAST_RESEND):
    cfg = tmp_path / f"{name}.toml"
    cfg.write_text(config)
    return subprocess.Popen([*CLI, "run", "--config", str(cfg), "--quiet", "--no-log",
                             "--summary", str(tmp_path / f"{name}.json"), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _result(tmp_path, name, proc, expect=(0,)):
    proc.stdout, proc.stderr = proc.communicate(timeout=900)
    assert proc.returncode in expect, proc.stdout + proc.stderr
    out = tmp_path / f"{name}.json"
    return json.loads(out.read_text()) if out.exists() else None, proc


def fly(tmp_path, name, *args, config=FAST_RESEND, expect=(0,)):
    return _result(tmp_path, name, _start(tmp_path, name, *args, config=config), expect)


def fly_together(tmp_path, flights: dict) -> dict:
    """Lockstep flights at once (each `run` in its own namespace): name -> summary."""
    procs = {name: _start(tmp_path, name, *args) for name, args in flights.items()}
    return {name: _result(tmp_path, name, proc)[0] for name, proc in procs.items()}


METRICS = ("ee_pos_err_max_m", "ee_rot_err_max_rad", "ee_pos_err_final_m",
           "ee_rot_err_final_rad", "ik_pos_err_max_m", "ik_rot_err_max_rad",
           "rotor_thrust_min_n", "rotor_thrust_max_n", "joint_torque_max_nm")


def test_lockstep_with_5pct_loss_flies_the_same_flight_and_counts_every_drop(tmp_path):
    flights = fly_together(tmp_path, {"clean": (), "lossy": ("--fault", "udp.loss=0.05",
                                                            "--fault", "can.loss=0.05")})
    clean, lossy = flights["clean"], flights["lossy"]
    assert lossy["stable"] and lossy["sim_time_s"] == pytest.approx(36.0)
    # lockstep re-sends recover every loss: the flight is the loss-free one, exactly
    for key in METRICS:
        assert lossy[key] == clean[key], key
    f = lossy["faults"]
    for stream in ("udp.sim_to_controller", "udp.controller_to_sim",
                   "can.sim_to_controller", "can.controller_to_sim"):
        injected, observed = f["injected"][stream], f["observed"][stream]
        assert injected["dropped"] > 0, stream
        assert injected["offered"] == observed["sent"], stream
        assert injected["dropped"] == observed["dropped"], stream     # nothing else lost
        assert injected["dropped"] / injected["offered"] == pytest.approx(0.05, abs=0.01)
    assert f["observed"]["lockstep"]["resends"] > 0
    assert f["observed"]["lockstep"]["missed"] == 0 and lossy["failsafe"] is None


def test_duplicated_and_reordered_datagrams_change_nothing_in_lockstep(tmp_path):
    flights = fly_together(tmp_path, {
        "clean": ("--scenario", "builtin:short_hop"),
        "messy": ("--scenario", "builtin:short_hop", "--fault", "udp.duplicate=0.1",
                  "--fault", "udp.reorder=0.1")})
    clean, messy = flights["clean"], flights["messy"]
    for key in METRICS:
        assert messy[key] == clean[key], key
    inj = messy["faults"]["injected"]["udp.controller_to_sim"]
    assert inj["duplicated"] > 0 and inj["reordered"] > 0


@pytest.mark.realtime
def test_realtime_with_20ms_delay_and_2pct_loss_completes_without_failsafe(tmp_path):
    # 20 ms on all four streams (a 40 ms round trip): the delay-tolerant profile flies it;
    # the default one loses its attitude damping at about 40 ms (docs/gains.md)
    with PaceProbe() as probe:              # did the machine keep the pace meanwhile?
        s, proc = fly(tmp_path, "rt", "--mode", "realtime", "--gains", "delay_tolerant",
                      "--fault", "udp.delay_s=0.02", "--fault", "can.delay_s=0.02",
                      "--fault", "udp.loss=0.02", config="", expect=(0, 1))
    with skip_if_the_machine_lags(s, probe):
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert s["stable"] and s["sim_time_s"] == pytest.approx(36.0)
        assert s["failsafe"] is None                       # the staleness rule never met
        assert s["faults"]["observed"]["max_command_age_s"] < 0.09
        injected = s["faults"]["injected"]
        for stream in ("udp.sim_to_controller", "udp.controller_to_sim",
                       "can.sim_to_controller", "can.controller_to_sim"):
            assert injected[stream]["delayed"] > 0, stream
        for stream in ("udp.sim_to_controller", "udp.controller_to_sim"):
            assert injected[stream]["dropped"] / injected[stream]["offered"] == pytest.approx(
                0.02, abs=0.01), stream
        assert s["wire"]["lockstep"]["reply_latency_ms"]["p50"] > 40.0   # the round trip


@pytest.mark.realtime
def test_realtime_commands_older_than_90ms_engage_the_failsafe(tmp_path):
    with PaceProbe() as probe:
        s, _ = fly(tmp_path, "late", "--mode", "realtime", "--scenario", "builtin:short_hop",
                   "--fault", "udp.controller_to_sim.delay_s=0.12", config="", expect=(1,))
    with skip_if_the_machine_lags(s, probe):
        fs = s["failsafe"]
        assert fs["reason"] == "controller commands stale"
        assert 0.09 <= fs["commands_age_s"] < 0.1
        assert s["stable"] is False


def test_pose_dropout_holds_the_pose_and_is_counted(tmp_path):
    s, _ = fly(tmp_path, "dropout", "--scenario", "builtin:short_hop",
               "--fault", "sensor.pose_dropout_s=[1.0, 1.2]",
               "--fault", "sensor.joint_dropout_s=[2.0, 2.1]")
    assert s["stable"] and s["sim_time_s"] == pytest.approx(4.0)
    assert s["faults"]["sensor"]["pose_samples_dropped"] == 5        # 25 Hz over 0.2 s
    assert s["faults"]["sensor"]["joint_ticks_held"] == 25           # 250 Hz over 0.1 s
    pose_link = s["wire"]["mavlink_sim_to_controller"]
    assert pose_link["messages"] == 2 * (100 - 5) + 4        # distinct: 95 poses, 4 HEARTBEATs
    assert pose_link["received"] == pose_link["sent"]         # re-sends (a loaded machine) included


def test_killing_the_controller_at_a_time_engages_the_failsafe(tmp_path):
    s, _ = fly(tmp_path, "killc", "--scenario", "builtin:short_hop",
               "--fault", "kill.controller_at_s=1.0", config="", expect=(1,))
    fs = s["failsafe"]
    # lockstep: the simulator knows the controller's process (`run` started it) and sees
    # it end at once, without waiting for stale commands
    assert re.fullmatch(r"the controller is lost: its process \(pid \d+\) has ended",
                        fs["reason"]), fs["reason"]
    assert 1.0 <= fs["engaged_at_s"] <= 1.0 + 0.1       # noticed within 100 ms of sim time


def test_killing_the_simulator_at_a_time_ends_the_run_with_a_message(tmp_path):
    s, proc = fly(tmp_path, "kills", "--scenario", "builtin:short_hop",
                  "--fault", "kill.simulator_at_s=1.0", config="", expect=(3,))
    assert s is None
    assert "the simulator left no summary" in proc.stderr
    assert "simulator has been silent" in proc.stderr       # the controller said why it quit


def test_bad_fault_options_stop_before_anything_starts(tmp_path):
    for bad, field in (("udp.loss=1.5", "run.faults.udp.loss"),
                       ("udp.sim_to_controller.los=0.1", "run.faults.udp.sim_to_controller.los"),
                       ("sensor.pose_dropout_s=[3, 1]", "run.faults.sensor.pose_dropout_s"),
                       ("udp.loss", "--fault")):
        proc = subprocess.run([*CLI, "run", "--no-log", "--fault", bad], capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 2, bad
        assert field in proc.stderr, (bad, proc.stderr)


def test_a_signed_link_flies_and_rejects_nothing_of_its_own(tmp_path):
    key = tmp_path / "mavlink.key"
    key.write_text(bytes(range(32)).hex() + "\n")
    s, _ = fly(tmp_path, "signed", "--scenario", "builtin:short_hop",
               config=f'[wire]\nsigning_key_file = "{key}"\n')
    assert s["stable"]
    assert s["config"]["wire"]["signing_key"] == "set (not shown)"
    w = s["wire"]
    assert w["mavlink_controller_to_sim"]["dropped"] == 0
    assert w["mavlink_sim_to_controller"]["dropped"] == 0


def test_a_bad_signing_key_file_names_the_field(tmp_path):
    key = tmp_path / "short.key"
    key.write_text("abcd\n")
    cfg = tmp_path / "run.toml"
    cfg.write_text(f'[wire]\nsigning_key_file = "{key}"\n')
    proc = subprocess.run([*CLI, "run", "--no-log", "--config", str(cfg)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and "run.wire.signing_key_file" in proc.stderr
