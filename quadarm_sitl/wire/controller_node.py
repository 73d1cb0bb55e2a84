"""The controller process: the flight firmware's stand-in (`quadarm-sitl controller`).

It listens for the simulator's MAVLink pose (paired into samples: wire/pose_pairing.py) and
JointState frames (in the tick window: wire/tick_window.py); when the three frames of tick
k are in, and the pose sample they announce has arrived, it steps its controller once (the
paper's, or any of the contract, quadarm_iface.controller) and answers tick k with
HIL_ACTUATOR_CONTROLS (time_usec = k * dt) and JointTorque A/B/C (Tick = k). Which ticks
it steps and answers, and how it waits, is the serving policy of its mode
(wire/controller_serving.py).
"""

from __future__ import annotations

import os
import select
import signal
import time

from quadarm_iface.controller import checked_commands, internals_of
from quadarm_iface.joint_bus import FrameAssembler, JointTorque, drain_bus
from quadarm_iface.ned import NedConversion
from quadarm_iface.status_text import (FAILURE_SEVERITY, FAILURE_TEXT_ID, TRACEBACK_SEVERITY,
                                       TRACEBACK_TEXT_ID, status_texts)
from quadarm_iface.telemetry import (LAYOUT_SEVERITY, LAYOUT_TEXT_ID, in_layout,
                                     internals_message, layout_of, layout_text, loggable,
                                     named_message)
from quadarm_iface.types import Measurements

from quadarm_sitl.config import RunConfig
from quadarm_sitl.config.wire import WireConfig
from quadarm_sitl.flight.controllers import ControllerFailure, build_controller, failure_of
from quadarm_sitl.wire.controller_serving import (ANSWER_AGAIN, END, FORGED_END, STEP,
                                                  LockstepServing, RealtimeServing)
from quadarm_sitl.wire.endpoint import CONTROLLER_TO_SIM, Endpoint
from quadarm_sitl.wire.pose_pairing import PosePairing
from quadarm_sitl.wire.stats import rate_hz


class SimulatorSilent(RuntimeError):
    pass


STARTUP_TIMEOUT_S = 60.0     # the simulator's first data (SPEC.md, staleness and failsafe)


class ControllerNode(Endpoint):
    def __init__(self, cfg: RunConfig, wire: WireConfig, can_interface: str,
                 mode: str = "lockstep", controller=None):
        """`controller`: any object of the contract (quadarm_iface.controller); default the
        paper's controller for cfg."""
        super().__init__(cfg, wire, can_interface, CONTROLLER_TO_SIM,
                         ("ATTITUDE", "LOCAL_POSITION_NED"))
        self.controller = build_controller(cfg) if controller is None else controller
        self.states = FrameAssembler("state")
        self.ned = NedConversion(wire.world_frame)
        self.poses = PosePairing(self.ned)
        self.sim_time = mode != "realtime"   # heartbeats and telemetry part of the answers
        self.serving = (RealtimeServing(wire.peer_timeout_s, wire.realtime_spin_s, self.dt)
                        if mode == "realtime"
                        else LockstepServing(wire.peer_timeout_s, wire.lockstep_spin_s))
        self.telemetry = wire.telemetry
        self.skipped_ticks = 0
        self.joint_arrivals = []     # wall times of complete joint-state ticks
        self._joint_stamp = 0.0
        self._pending = []           # (tick, JointState) waiting to be served
        self.last_tick = -1          # the tick last stepped
        self._last_answer = ([], [])     # its datagrams and frames (answered again on a re-send)
        self.steps = 0
        self.step_cpu_s = 0.0        # CPU time in the controller's own step (not the wire's)
        self.newest_tick = -1        # the newest tick heard from the simulator
        self._newest_wall = time.perf_counter()   # when it was heard
        self.forged_end_of_run = 0   # EndOfRun frames of a tick already answered: ignored
        self.finished = False
        self.failure: ControllerFailure | None = None   # the controller's, once it failed
        self._layout = None          # its own internals' layout, announced with the first

    def receive(self) -> bool:
        """Read what has arrived; True when it held a valid message of the simulator (a
        MAVLink message of its ids, or a joint-state frame in the tick window)."""
        heard = False
        for data, _addr in self.udp.recv_all():
            for m in self.mav.parse(data):
                heard = True
                if m.get_type() != "HEARTBEAT":
                    self.poses.add(m)
        received = self.can_counts["received"]
        states = drain_bus(self.bus, self.joints, self.states, self.can_counts,
                           self._state_in_window)
        heard = heard or self.can_counts["received"] > received
        if states:
            now = time.perf_counter()
            self.joint_arrivals += [now] * sum(not s.end_of_run for s in states)
            self._pending += [(self.window.unwrap(s.tick, self.newest_tick), s) for s in states]
        return heard

    def _state_in_window(self, tick16: int) -> bool:
        """A JointState frame belongs to a tick the simulator can have reached (SPEC.md):
        the tick window's rule, ahead of the newest tick heard by twice the ticks of the
        wall time since it was heard (a simulator that has given us up runs on without
        waiting, frames of it may be lost, and one paced by the wall clock went on while
        we were away)."""
        k = self.window.unwrap(tick16, self.newest_tick)
        now = time.perf_counter()
        if not self.window.heard(k, self.last_tick, self.newest_tick,
                                 2 * (now - self._newest_wall) / self.dt):
            return False
        if k > self.newest_tick:
            self.newest_tick, self._newest_wall = k, now
        return True

    def serve_pending(self) -> None:
        """Carry out the serving policy's plan for the pending states (stopping at a
        failure of the controller or at the run's end)."""
        if self.failure is not None:
            self._pending = []
            return
        plan = self.serving.plan(self._pending, self.last_tick, self.poses.latest_count,
                                 self.poses.latest is not None)
        self._pending = plan.keep
        for action, k, state in plan.actions:
            if self.failure is not None:
                self._pending = []
                return
            if action == END:
                self.finished = True
                self._pending = []
                return
            if action == FORGED_END:
                self.forged_end_of_run += 1
            elif action == ANSWER_AGAIN:
                self.transmit(*self._last_answer)
            else:
                self.step(k, state, answer=action == STEP)
                self.skipped_ticks += action != STEP

    def step(self, k: int, state, answer: bool = True) -> None:
        """Step the controller for tick k and answer it (or, with `answer` False, keep the
        answer unsent: real time answers only the newest tick)."""
        t = k * self.dt
        kill_at = self.cfg.faults.kill_controller_at_s
        if kill_at is not None and t >= kill_at:
            os.kill(os.getpid(), signal.SIGKILL)          # injected fault: the controller dies
        if state.fresh:
            self._joint_stamp = t
        pose = self.poses.latest
        meas = Measurements(t, pose.stamp_s, pose.p_world_m, pose.euler_zyx_rad,
                            self._joint_stamp, state.q_joint_rad)
        t0 = time.process_time()
        try:
            cmd = checked_commands(self.controller.step(t, meas))
        except Exception as exc:   # noqa: BLE001 - a controller's error ends its flight, reported
            self._fail(failure_of(exc))
            return
        finally:
            self.step_cpu_s += time.process_time() - t0
        if self.steps == 0:
            self.restart_accounts()     # the run's accounts start with the first answer
            self.step_cpu_s = 0.0
        pack = self.mav.pack if answer else self.mav.encode
        sim_time = self.sim_time
        datagrams = []
        if sim_time and k % round(self.cfg.conditions.control_rate_hz) == 0:
            datagrams.append(pack(self.mav.heartbeat(vehicle=False)))   # 1 Hz of sim time
        if self.telemetry and sim_time:
            datagrams += self._telemetry(k, pack)          # lockstep: part of the answer
        datagrams.append(pack(self.mav.actuator_controls(
            k * self.dt_us, cmd.rotor_thrust_n, self.wire.thrust_full_scale_n)))
        frames = self.joints.encode_torque(JointTorque(k, cmd.joint_torque_nm, 0))
        self.last_tick, self._last_answer = k, (datagrams, frames)
        if answer:
            self.transmit(datagrams, frames)
            if self.telemetry and not sim_time:     # real time: after the commands
                for datagram in self._telemetry(k, pack):
                    self.udp.send(datagram)
        self.steps += 1

    def _fail(self, failure: ControllerFailure) -> None:
        """Tell the simulator why (STATUSTEXT: the traceback, then the reason) and stop
        serving: the flight ends through the simulator's failsafe."""
        self.failure = failure
        for text, severity, text_id in ((failure.traceback, TRACEBACK_SEVERITY,
                                         TRACEBACK_TEXT_ID),
                                        (failure.reason, FAILURE_SEVERITY, FAILURE_TEXT_ID)):
            for m in status_texts(text, severity, text_id):
                self.udp.send(self.mav.pack(m))
        self.finished = True

    def _telemetry(self, k: int, pack) -> list[bytes]:
        """The controller's internals of tick k as DEBUG_FLOAT_ARRAY (SPEC.md): the paper's
        layout (array_id 1), none (array_id 0), or its own names (array_id 2, their
        layout announced before the first by STATUSTEXT)."""
        named = loggable(internals_of(self.controller))
        if named is None or in_layout(named) is not None:
            return [pack(internals_message(k * self.dt_us, named))]
        out = []
        if self._layout is None:
            self._layout = layout_of(named)
            out = [pack(m) for m in status_texts(layout_text(self._layout), LAYOUT_SEVERITY,
                                                 LAYOUT_TEXT_ID)]
        return out + [pack(named_message(k * self.dt_us, named, self._layout))]

    def serve(self) -> dict:
        """Answer ticks until EndOfRun. Raises SimulatorSilent when the simulator goes
        quiet for `peer_timeout_s` (or never starts within STARTUP_TIMEOUT_S)."""
        last_rx = None
        started = time.monotonic()
        self.pin_cpu("controller")
        fds = [self.udp, self.bus]
        next_heartbeat = 0.0
        while not self.finished:
            now = time.monotonic()
            if now >= next_heartbeat and self.serving.wall_heartbeats(self.steps):
                self.udp.send(self.mav.pack(self.mav.heartbeat(vehicle=False)))
                next_heartbeat = now + 1.0
            ready = self.serving.wait(fds, self.steps, self.joint_arrivals[-1]
                                      if self.joint_arrivals else None)
            now = time.monotonic()
            if ready:
                if self.receive():            # only the simulator's own messages count
                    last_rx = now
                self.serve_pending()
            if last_rx is None and now - started > STARTUP_TIMEOUT_S:
                raise SimulatorSilent(f"no data from the simulator within {STARTUP_TIMEOUT_S} s")
            elif last_rx is not None and now - last_rx > self.wire.peer_timeout_s:
                if self.receive():            # a last look first: a process stopped and
                    last_rx = now            # continued between its wait and its clock
                    self.serve_pending()     # has the simulator's data waiting
                    continue
                raise SimulatorSilent(f"the simulator has been silent for "
                                      f"{self.wire.peer_timeout_s} s (last data at tick "
                                      f"{max(self.newest_tick, 0)})")
        if self.failure is None:
            self._linger()
        return self.report()

    def _linger(self, seconds: float = 0.2) -> None:
        """After EndOfRun: read what is still on its way (the repeats), then stop."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            if select.select([self.udp, self.bus], [], [], left)[0]:
                self.receive()

    def report(self) -> dict:
        return {"steps": self.steps, "skipped_ticks": self.skipped_ticks,
                "rates_hz": {"pose": rate_hz(self.poses.arrivals),
                             "joint_state": rate_hz(self.joint_arrivals)},
                "forged_end_of_run": self.forged_end_of_run, "step_cpu_s": self.step_cpu_s,
                **self.accounts()}
