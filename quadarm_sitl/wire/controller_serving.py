"""When the controller process steps and answers (firmware_iface/SPEC.md), per mode, as the
simulator's links (quadarm_sitl.wire.sim_links) decide when it sends and waits:

- `LockstepServing`: every tick once and in order, stepped when the pose its JointState
  announces is in; a tick sent again (a re-send) is answered again from the cache; the
  answer carries the 1 Hz HEARTBEAT of sim time and the telemetry.
- `RealtimeServing`: every new tick stepped with the latest pose (the controller's filters
  and integrators keep their fixed step), only the newest answered; the telemetry follows
  the commands.

Both take `(tick, JointState)` pairs, the tick unwrapped (quadarm_sitl.wire.tick_window).
A policy decides from the values the controller node passes in and returns its decision
(a `Plan`); the node carries it out on its own state (wire/controller_node.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from quadarm_sitl.wire.waits import wait_readable, wait_readable_spin_first

# what a plan asks of the node, tick by tick (`Plan.actions`)
STEP = "step"                # step the controller for the tick and answer it
STEP_UNANSWERED = "step unanswered"   # step it, keep the answer unsent (skipped)
ANSWER_AGAIN = "answer again"   # the tick was sent again: the last answer once more
FORGED_END = "forged end"    # an EndOfRun of a tick already answered: counted, ignored
END = "end"                  # the run's EndOfRun: the node stops serving


@dataclass
class Plan:
    """What to do with the pending states: `actions`, `(action, tick, JointState)` in
    order (the node stops at a failure of the controller, or at END), and `keep`, the
    states still waiting for their pose."""
    actions: list = field(default_factory=list)
    keep: list = field(default_factory=list)


def _ends_the_run(k: int, last_tick: int) -> bool:
    """An EndOfRun counts when it belongs to the run's end: its Tick is the tick after
    the last one answered, or later (one of an answered tick is forged)."""
    return k > last_tick


def _wait_at_most(peer_timeout_s: float) -> float:
    """The longest sleep of one wait (perf_counter clock): 0.2 s, or less when the
    simulator's silence must be judged sooner."""
    return time.perf_counter() + min(0.2, peer_timeout_s / 4)


class LockstepServing:
    def __init__(self, peer_timeout_s: float, spin_s: float):
        self.peer_timeout_s, self.spin_s = peer_timeout_s, spin_s

    def wall_heartbeats(self, steps: int) -> bool:
        return steps == 0          # discovery only: then 1 Hz of sim time, in the answers

    def wait(self, fds, steps: int, last_joint_arrival: float | None) -> list:
        """Poll for `lockstep_spin_s` first once ticks flow (the simulator's step)."""
        until = _wait_at_most(self.peer_timeout_s)
        if steps > 0:
            return wait_readable_spin_first(fds, until, self.spin_s)
        return wait_readable(fds, until, until)

    def plan(self, pending: list, last_tick: int, announced_pose: int | None,
             pose_ready: bool) -> Plan:
        """`announced_pose`: the PoseCount of the latest pose sample (None: none yet).
        Each tick after the last is stepped in order once its pose is in."""
        plan = Plan()
        for k, state in pending:
            if state.end_of_run:
                if _ends_the_run(k, last_tick):
                    plan.actions.append((END, k, state))
                    plan.keep = []
                    return plan
                plan.actions.append((FORGED_END, k, state))
            elif k == last_tick:
                plan.actions.append((ANSWER_AGAIN, k, state))      # a re-send
            elif k < last_tick:
                continue                                            # an older duplicate
            elif state.pose_count == announced_pose:
                plan.actions.append((STEP, k, state))
                last_tick = k
            else:
                plan.keep.append((k, state))                        # its pose is on its way
        plan.keep = plan.keep[-4:]
        return plan


class RealtimeServing:
    def __init__(self, peer_timeout_s: float, spin_s: float, dt: float):
        self.peer_timeout_s, self.spin_s, self.dt = peer_timeout_s, spin_s, dt

    def wall_heartbeats(self, steps: int) -> bool:
        return True                # 1 Hz of wall time, throughout

    def wait(self, fds, steps: int, last_joint_arrival: float | None) -> list:
        """Asleep until `realtime_spin_s` before the next tick's data is due (a tick after
        the last one came), then polling until a tick after that."""
        until = _wait_at_most(self.peer_timeout_s)
        now = time.perf_counter()
        spin, dt = self.spin_s, self.dt
        if spin > 0 and last_joint_arrival is not None:
            due = last_joint_arrival + dt
            if now < due + dt:
                return wait_readable(fds, min(until, due + dt), due - spin)
        return wait_readable(fds, until, until)

    def plan(self, pending: list, last_tick: int, announced_pose: int | None,
             pose_ready: bool) -> Plan:
        """Every new tick stepped with the latest pose, the newest alone answered."""
        plan = Plan()
        for k, state in pending:
            if state.end_of_run:
                if _ends_the_run(k, last_tick):
                    plan.actions.append((END, k, state))
                    return plan
                plan.actions.append((FORGED_END, k, state))
        ticks = [(k, state) for k, state in pending if not state.end_of_run]
        if not ticks or not pose_ready:
            plan.keep = ticks[-1:]
            return plan
        for i, (k, state) in enumerate(ticks):
            if k > last_tick:
                newest = i == len(ticks) - 1
                plan.actions.append((STEP if newest else STEP_UNANSWERED, k, state))
                last_tick = k
        return plan
