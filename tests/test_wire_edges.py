"""The wire's edges: single foreign frames, datagrams and early ends that must not crash a
process, end a flight, blind a time-out or mis-stamp the log. Real processes in a
private namespace (tests/fuzz_jobs.py), real sockets and buses."""

import json
import socket
import subprocess
import sys
import threading
import time

import can
import numpy as np
import pytest
from mcap.reader import make_reader

import quadarm_sitl.wire.faults as faults_module
from quadarm_iface.joint_bus import (FrameAssembler, JointBusCodec, JointState, drain_bus,
                                     new_bus_counts)
from quadarm_sitl.config.faults import StreamFaults
from quadarm_sitl.wire.faults import FaultyOutput
from quadarm_sitl.wire.links import PythonCanJointBus
from quadarm_sitl.wire.reports import merge
from quadarm_sitl.flightlog import topics
from quadarm_sitl.flightlog.reader import read_log

from netns import have_netns, run_job
from realtime_pace import PaceProbe, skip_if_the_machine_lags
from quadarm_sitl.config import shipped_control_rate_hz

needs_netns = pytest.mark.skipif(not have_netns(), reason="no private network namespace here")
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]


@pytest.fixture(scope="module")
def edges():
    """One logged lockstep flight that meets a JointTorque frame for a tick 'ahead'
    (Tick 0xFFF0 at tick ~100), five datagrams on the CAN port that are no frame, and
    forged EndOfRun sets of tick 0 and of a tick 5 back."""
    return run_job("can_edges", "lockstep", jobs="fuzz_jobs.py")


def _indexed_summary(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages())
    return summary, n


@needs_netns
def test_a_torque_frame_for_a_tick_not_flown_is_dropped_and_the_log_stays_whole(edges):
    assert edges["started"] and edges["sim"]["rc"] == 0, edges["sim"]["stderr"]
    can_counts = edges["summary"]["wire"]["simulator"]["can"]
    assert can_counts["out_of_window"] == edges["sent"]["torque_ahead"] == 5
    assert can_counts["received"] == edges["report"]["can"]["sent"]
    summary, n = _indexed_summary(edges["log"])          # finished: footer and indexes
    assert summary is not None and n > 0
    log = read_log(edges["log"], topics=(topics.CAN_JOINT_BUS,))
    assert log.complete and min(t for t, _ in log.topic(topics.CAN_JOINT_BUS)) >= 0


@needs_netns
def test_a_datagram_on_the_can_port_that_is_no_frame_is_counted_and_the_bus_goes_on(edges):
    assert edges["controller"]["rc"] == 0, edges["controller"]["stderr"]
    assert edges["summary"]["wire"]["simulator"]["can"]["unreadable"] == 5
    assert edges["report"]["can"]["unreadable"] == 5
    assert edges["summary"]["stable"] and edges["summary"]["sim_time_s"] == 4.0


@needs_netns
def test_a_forged_end_of_run_of_a_tick_already_answered_is_ignored(edges):
    report, summary = edges["report"], edges["summary"]
    assert report["forged_end_of_run"] == 2          # tick 0, and a tick 5 back
    assert report["steps"] == 1000                    # the controller flew on to the end
    assert summary["failsafe"] is None and summary["stable"]


def test_fd_remote_error_and_extended_frames_are_not_decoded_as_classic_frames():
    codec = JointBusCodec()
    tx = can.Bus(interface="virtual", channel="edges-fd", receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel="edges-fd", receive_own_messages=False)
    good = codec.encode_state(JointState(7, np.zeros(5), 0, True, False))
    data = bytes(good[0].data)
    shapes = {
        "malformed": [can.Message(arbitration_id=0x110, data=data, is_fd=True, is_extended_id=False),
                      can.Message(arbitration_id=0x110, is_remote_frame=True, dlc=8,
                                  is_extended_id=False),
                      can.Message(arbitration_id=0x110, data=data, is_error_frame=True,
                                  is_extended_id=False)],
        "foreign": [can.Message(arbitration_id=0x110, data=data, is_extended_id=True),
                    can.Message(arbitration_id=0x1ABCDE, data=data, is_extended_id=True)],
    }
    try:
        for frames in shapes.values():
            for f in frames:
                tx.send(f)
        counts = new_bus_counts()
        assert drain_bus(PythonCanJointBus(rx), codec, FrameAssembler("state"), counts) == []
        assert counts["received"] == 0
        assert counts["malformed"] == len(shapes["malformed"])
        assert counts["foreign"] == len(shapes["foreign"])
    finally:
        tx.shutdown()
        rx.shutdown()


@needs_netns
def test_foreign_traffic_does_not_blind_the_controllers_peer_timeout():
    r = run_job("flooded_peer_timeout", "lockstep", jobs="fuzz_jobs.py")
    assert r["started"]
    assert r["controller"]["rc"] == 3 and "silent" in r["controller"]["stderr"]
    # peer_timeout_s is 2 s: the flood of foreign traffic must not keep it from expiring
    assert r["controller_exit_after_kill_s"] < 6.0, r


@needs_netns
@pytest.mark.realtime
def test_a_controller_away_for_1_5_s_follows_the_ticks_that_went_on_and_ends_on_end_of_run():
    with PaceProbe() as probe:
        r = run_job("paused_controller", "realtime", jobs="fuzz_jobs.py")
    assert r["started"]
    s = r["summary"]
    with skip_if_the_machine_lags(merge(s, r["report"]) if s else None, probe):
        assert s["failsafe"]["reason"] == "controller commands stale"
        assert s["wire"]["lockstep"]["missed"] > 0              # the simulator went on
        # the controller rejoined the ticks that ran on, and ended on EndOfRun, not silence
        assert r["controller"]["rc"] == 0, r["controller"]["stderr"]
        assert "silent" not in r["controller"]["stderr"]


@needs_netns
def test_an_early_end_is_stamped_where_it_happened(tmp_path):
    log_path, summary_path = tmp_path / "early.mcap", tmp_path / "s.json"
    proc = subprocess.run([*CLI, "run", "--scenario", "builtin:short_hop", "--quiet",
                           "--fault", "kill.controller_at_s=1.0", "--log", str(log_path),
                           "--summary", str(summary_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stdout + proc.stderr          # the failsafe's end
    summary = json.loads(summary_path.read_text())
    dt = 1.0 / shipped_control_rate_hz()
    end_tick = round(summary["sim_time_s"] / dt)
    assert summary["sim_time_s"] < 2.0
    log = read_log(log_path, topics=(topics.CAN_JOINT_BUS,))
    ends = [(t, d["signals"]) for t, d in log.topic(topics.CAN_JOINT_BUS)
            if d["signals"] and d["signals"].get("EndOfRun")]
    assert len(ends) == 3                               # JointStateC, sent three times
    assert {s["Tick"] for _t, s in ends} == {end_tick}
    assert {t for t, _s in ends} == {round(end_tick * dt * 1e9)}
    summary_mcap, _n = _indexed_summary(log_path)
    assert summary_mcap.statistics.message_end_time <= round(end_tick * dt * 1e9)


def test_fault_counts_equal_what_went_on_the_wire():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.5)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    arrived = []

    def receive():                # read as they come: a full socket buffer would drop
        try:
            while True:
                arrived.append(rx.recv(64))
        except (TimeoutError, OSError):
            pass
    reader = threading.Thread(target=receive)
    reader.start()
    events = []
    out = FaultyOutput(StreamFaults(loss=0.1, delay_s=0.001, jitter_s=0.002, duplicate=0.5,
                                    reorder=0.5), lambda d: tx.sendto(d, rx.getsockname()),
                       seed=3, stream="udp.sim_to_controller",
                       on_fault=lambda stream, kind: events.append(
                           (kind, threading.current_thread() is threading.main_thread())))
    try:
        for i in range(400):
            out(i.to_bytes(4, "little"))
            time.sleep(0.0002)
        deadline = time.monotonic() + 5
        while out.counts["pending"] and time.monotonic() < deadline:
            time.sleep(0.01)
        reader.join()             # ends 0.5 s after the last datagram
        c = out.counts
        assert c["duplicated"] > 0 and c["reordered"] > 0 and c["delayed"] > 0
        assert c["pending"] == 0
        assert c["offered"] - c["dropped"] + c["duplicated"] == c["sent"] == len(arrived)
        # every decision is an event of the log, written from the sender's thread
        kinds = [k for k, _ in events]
        for kind in ("dropped", "duplicated", "delayed", "reordered"):
            assert kinds.count(kind) == c[kind], kind
        assert all(main for _, main in events)
    finally:
        out.close()
        rx.close()
        tx.close()
    assert not any(t.name == "fault-delay-line" and t.is_alive() for t in threading.enumerate())
    assert not hasattr(faults_module, "_delay_line")      # no module-global thread
