"""Each side of the tick owns its state: the controller's serving policies decide from the
values they are given and return a plan (wire/controller_serving.py), and the simulator
logs its own injected faults (wire/simulator.py)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from netns import have_netns
from quadarm_iface.joint_bus import JointState
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import read_log
from quadarm_sitl.wire.controller_serving import (ANSWER_AGAIN, END, FORGED_END, STEP,
                                                  STEP_UNANSWERED, LockstepServing,
                                                  RealtimeServing)

Q = np.zeros(5)


def state(k: int, pose_count: int = 7, end: bool = False) -> tuple[int, JointState]:
    return k, JointState(k, Q, pose_count, True, end)


def actions(plan) -> list:
    return [(action, k) for action, k, _state in plan.actions]


def test_lockstep_plans_each_tick_in_order_and_keeps_those_whose_pose_is_on_its_way():
    serving = LockstepServing(peer_timeout_s=2.0, spin_s=0.0)
    pending = [state(4), state(5), state(6), state(6, end=True), state(7, pose_count=8),
               state(3)]
    plan = serving.plan(pending, last_tick=5, announced_pose=7, pose_ready=True)
    # tick 4 an older duplicate, 5 a re-send, 6 stepped, EndOfRun of 6 (answered) forged
    assert actions(plan) == [(ANSWER_AGAIN, 5), (STEP, 6), (FORGED_END, 6)]
    assert [k for k, _s in plan.keep] == [7]              # pose 8 not in yet
    plan = serving.plan([state(8, end=True), state(9)], last_tick=7, announced_pose=7,
                        pose_ready=True)
    assert actions(plan) == [(END, 8)] and plan.keep == []


def test_realtime_plans_every_new_tick_and_answers_the_newest_alone():
    serving = RealtimeServing(peer_timeout_s=2.0, spin_s=0.0, dt=0.004)
    pending = [state(2, end=True), state(3), state(4), state(5)]
    plan = serving.plan(pending, last_tick=3, announced_pose=None, pose_ready=True)
    assert actions(plan) == [(FORGED_END, 2), (STEP_UNANSWERED, 4), (STEP, 5)]
    plan = serving.plan([state(6)], last_tick=5, announced_pose=None, pose_ready=False)
    assert plan.actions == [] and [k for k, _s in plan.keep] == [6]   # no pose yet


@pytest.mark.slow
@pytest.mark.netns
@pytest.mark.skipif(not have_netns(), reason="no private network namespace here")
def test_the_simulator_logs_each_fault_injected_on_its_outputs(tmp_path):
    log, out = tmp_path / "lossy.mcap", tmp_path / "lossy.json"
    proc = subprocess.run([sys.executable, "-m", "quadarm_sitl.cli", "run", "--quiet",
                           "--scenario", "builtin:short_hop", "--fault", "udp.loss=0.05",
                           "--log", str(log), "--summary", str(out)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    injected = json.loads(out.read_text())["faults"]["injected"]
    events = [ev["detail"] for _t, ev in read_log(log).topic(T.WIRE_EVENTS)
              if ev["event"] == "fault"]
    logged = [e for e in events if e["stream"] == "udp.sim_to_controller"]
    assert injected["udp.sim_to_controller"]["dropped"] > 0
    assert len(logged) == injected["udp.sim_to_controller"]["dropped"]
    assert {e["kind"] for e in logged} == {"dropped"}
