"""When the controller process steps and answers (firmware_iface/SPEC.md), per mode, as the
simulator's links (quadarm_sitl.wire.sim_links) decide when it sends and waits:

- `LockstepServing`: every tick once and in order, stepped when the pose its JointState
  announces is in; a tick sent again (a re-send) is answered again from the cache; the
  answer carries the 1 Hz HEARTBEAT of sim time and the telemetry.
- `RealtimeServing`: every new tick stepped with the latest pose (the controller's filters
  and integrators keep their fixed step), only the newest answered; the telemetry follows
  the commands.

Both take `(tick, JointState)` pairs, the tick unwrapped (quadarm_sitl.wire.tick_window).
"""

from __future__ import annotations

import time

from quadarm_sitl.wire.waits import wait_readable, wait_readable_spin_first


def _wait_at_most(node) -> float:
    """The longest sleep of one wait (perf_counter clock): 0.2 s, or less when the
    simulator's silence must be judged sooner."""
    return time.perf_counter() + min(0.2, node.wire.peer_timeout_s / 4)


class LockstepServing:
    sim_time = True                # heartbeats and telemetry are part of the answers

    def wall_heartbeats(self, node) -> bool:
        return node.steps == 0     # discovery only: then 1 Hz of sim time, in the answers

    def wait(self, node, fds) -> list:
        """Poll for `lockstep_spin_s` first once ticks flow (the simulator's step)."""
        until = _wait_at_most(node)
        if node.steps > 0:
            return wait_readable_spin_first(fds, until, node.wire.lockstep_spin_s)
        return wait_readable(fds, until, until)

    def serve(self, node, pending: list) -> list:
        """Step what can be stepped; returns the states still waiting for their pose."""
        keep = []
        for k, state in pending:
            if node.failure is not None:
                return []
            if node.ends_the_run(k, state):
                node.finished = True
                return []
            if state.end_of_run or k < node.last_tick:
                continue                                  # an older duplicate: dropped
            if k == node.last_tick:
                node.answer_again()                       # a re-send: answered again
            elif node.poses.announced(state.pose_count):
                node.step(k, state)
            else:
                keep.append((k, state))                   # its pose is still on its way
        return keep[-4:]


class RealtimeServing:
    sim_time = False

    def wall_heartbeats(self, node) -> bool:
        return True                # 1 Hz of wall time, throughout

    def wait(self, node, fds) -> list:
        """Asleep until `realtime_spin_s` before the next tick's data is due (a tick after
        the last one came), then polling until a tick after that."""
        until = _wait_at_most(node)
        now = time.perf_counter()
        spin, dt = node.wire.realtime_spin_s, node.dt
        if spin > 0 and node.joint_arrivals:
            due = node.joint_arrivals[-1] + dt
            if now < due + dt:
                return wait_readable(fds, min(until, due + dt), due - spin)
        return wait_readable(fds, until, until)

    def serve(self, node, pending: list) -> list:
        if any(node.ends_the_run(k, state) for k, state in pending):
            node.finished = True
            return []
        pending = [(k, state) for k, state in pending if not state.end_of_run]
        if not pending or node.poses.latest is None:
            return pending[-1:]
        for i, (k, state) in enumerate(pending):
            if k > node.last_tick and node.failure is None:
                newest = i == len(pending) - 1
                node.step(k, state, answer=newest)
                node.skipped_ticks += not newest
        return []
