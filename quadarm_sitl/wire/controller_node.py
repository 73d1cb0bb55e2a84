"""The controller process: the flight firmware's stand-in (`quadarm-sitl controller`).

It listens for the simulator's MAVLink pose (ATTITUDE + LOCAL_POSITION_NED, paired by
time_boot_ms) and JointState frames; when the three frames of tick k are in, and the pose
count they announce has arrived, it steps its controller once (the paper's, or any of
the contract, quadarm_iface.controller) and answers tick k
with HIL_ACTUATOR_CONTROLS (time_usec = k * dt) and JointTorque A/B/C (Tick = k). A tick
sent again (a re-send) is answered again from the cache, without stepping again.
"""

from __future__ import annotations

import os
import select
import signal
import time
from dataclasses import dataclass

import numpy as np

from quadarm_iface.controller import checked_commands, internals_of
from quadarm_iface.joint_bus import (FrameAssembler, JointTorque, TICK_MODULO, drain_bus,
                                     ticks_ahead)
from quadarm_iface.mavlink_wire import NedConversion
from quadarm_iface.status_text import (FAILURE_SEVERITY, FAILURE_TEXT_ID, TRACEBACK_SEVERITY,
                                       TRACEBACK_TEXT_ID, status_texts)
from quadarm_iface.telemetry import (LAYOUT_SEVERITY, LAYOUT_TEXT_ID, in_layout,
                                     internals_message, layout_of, layout_text, loggable,
                                     named_message)
from quadarm_iface.types import Measurements

from quadarm_sitl.config import RunConfig
from quadarm_sitl.config.wire import WireConfig
from quadarm_sitl.flight.controllers import ControllerFailure, build_controller, failure_of
from quadarm_sitl.wire.endpoint import CONTROLLER_TO_SIM, Endpoint
from quadarm_sitl.wire.realtime import pin_to_cpu, wait_readable, wait_readable_spin_first
from quadarm_sitl.wire.stats import rate_hz


class SimulatorSilent(RuntimeError):
    pass


STARTUP_TIMEOUT_S = 60.0     # the simulator's first data (SPEC.md, staleness and failsafe)


@dataclass
class _Pose:
    stamp_ms: int
    att: object = None
    pos: object = None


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
        self.realtime = mode == "realtime"
        self.telemetry = wire.telemetry
        self.skipped_ticks = 0
        self.pose_arrivals = []      # wall times of complete pose samples
        self.joint_arrivals = []     # wall times of complete joint-state ticks
        self.poses_received = 0
        self._partial: dict[int, _Pose] = {}
        self._pose = None            # (stamp_s, p_world, euler_world)
        self._last_pose_ms = -1
        self._joint_stamp = 0.0
        self._pending = []           # JointStates waiting for their pose
        self._cache = None           # (tick16, datagram, frames) of the last answer
        self._tick_base = 0          # unwrapping of the 16-bit tick
        self._last_tick16 = None
        self.steps = 0
        self._newest16 = TICK_MODULO - 1   # the newest tick heard from the simulator (-1)
        self._newest_wall = time.perf_counter()   # when it was heard
        self.forged_end_of_run = 0   # EndOfRun frames of a tick already answered: ignored
        self.finished = False
        self.failure: ControllerFailure | None = None   # the controller's, once it failed
        self._layout = None          # its own internals' layout, announced with the first

    def _on_mavlink(self, m) -> None:
        stamp = int(m.time_boot_ms)
        if stamp <= self._last_pose_ms:
            return                   # a re-sent pose already used
        part = self._partial.setdefault(stamp, _Pose(stamp))
        if m.get_type() == "ATTITUDE":
            part.att = m
        else:
            part.pos = m
        if part.att is not None and part.pos is not None:
            del self._partial[stamp]
            self._last_pose_ms = stamp
            self.poses_received += 1
            self.pose_arrivals.append(time.perf_counter())
            euler_ned = np.array([part.att.yaw, part.att.pitch, part.att.roll])
            p_ned = np.array([part.pos.x, part.pos.y, part.pos.z])
            self._pose = (stamp * 1e-3, self.ned.position_from_ned(p_ned),
                          self.ned.euler_from_ned(euler_ned))

    def receive(self) -> bool:
        """Read what has arrived; True when it held a valid message of the simulator (a
        MAVLink message of its ids, or a joint-state frame in the tick window)."""
        heard = False
        for data, _addr in self.udp.recv_all():
            for m in self.mav.parse(data):
                heard = True
                if m.get_type() != "HEARTBEAT":
                    self._on_mavlink(m)
        received = self.can_counts["received"]
        states = drain_bus(self.bus, self.joints, self.states, self.can_counts,
                           self._state_in_window)
        heard = heard or self.can_counts["received"] > received
        if states:
            now = time.perf_counter()
            self.joint_arrivals += [now] * sum(not s.end_of_run for s in states)
            self._pending += states
        return heard

    def _state_in_window(self, tick16: int) -> bool:
        """A JointState frame belongs to a tick the simulator can have reached (SPEC.md):
        not older than `late_window_ticks` (1 s) before the tick last answered (re-sends
        and late duplicates are in), and not more than `late_window_ticks` ahead of the
        newest tick heard, plus twice the ticks of the wall time since it was heard (a
        simulator that has given us up runs on without waiting, frames of it may be lost,
        and one paced by the wall clock went on while we were away). Frames of far past or
        far future ticks are dropped."""
        last16 = self._cache[0] if self._cache is not None else TICK_MODULO - 1
        behind_last = ticks_ahead(tick16, last16)
        if behind_last <= 0:         # no tick before 0: the unwrapped tick stays >= 0
            last = self._tick_base + last16 if self._cache is not None else -1
            if behind_last < -self.late_window_ticks or last + behind_last < 0:
                return False
        ahead = ticks_ahead(tick16, self._newest16)
        if ahead > 0:
            now = time.perf_counter()
            if ahead > self.late_window_ticks + 2 * (now - self._newest_wall) / self.dt:
                return False
            self._newest16, self._newest_wall = tick16, now
        return True

    def _ends_the_run(self, state) -> bool:
        """EndOfRun counts when it belongs to the run's end: its Tick is the tick after
        the last one answered, or later. One of an answered tick is counted and ignored."""
        if not state.end_of_run:
            return False
        if self._cache is not None and ticks_ahead(state.tick, self._cache[0]) <= 0:
            self.forged_end_of_run += 1
            return False
        return True

    def _unwrap(self, tick16: int) -> int:
        if self._last_tick16 is not None and tick16 < self._last_tick16 - TICK_MODULO // 2:
            self._tick_base += TICK_MODULO
        self._last_tick16 = tick16
        return self._tick_base + tick16

    def _serve_pending(self) -> None:
        if self.realtime:
            self._serve_newest()
            return
        keep = []
        for state in self._pending:
            if self.failure is not None:
                return
            if self._ends_the_run(state):
                self.finished = True
                return
            if state.end_of_run:
                continue
            if self._cache is not None:
                behind = (self._cache[0] - state.tick) % TICK_MODULO
                if behind == 0:
                    self.transmit(self._cache[1], self._cache[2])  # a re-send: answer again
                    continue
                if behind < TICK_MODULO // 2:
                    continue                                    # an older duplicate: drop
            if self.poses_received % 256 != state.pose_count or self._pose is None:
                keep.append(state)                              # wait for the pose
                continue
            self._step(state)
        self._pending = keep[-4:]

    def _serve_newest(self) -> None:
        """Real time: step through every new tick with the latest pose (the controller's
        filters and integrators keep their fixed step), answer only the newest."""
        pending, self._pending = self._pending, []
        if any(self._ends_the_run(state) for state in pending):
            self.finished = True
            return
        pending = [state for state in pending if not state.end_of_run]
        if not pending or self._pose is None:
            self._pending = pending[-1:]
            return
        for i, state in enumerate(pending):
            ahead = 1 if self._cache is None else (state.tick - self._cache[0]) % TICK_MODULO
            if 0 < ahead < TICK_MODULO // 2 and self.failure is None:
                newest = i == len(pending) - 1
                self._step(state, answer=newest)
                self.skipped_ticks += not newest

    def _step(self, state, answer: bool = True) -> None:
        k = self._unwrap(state.tick)
        t = k * self.dt
        kill_at = self.cfg.faults.kill_controller_at_s
        if kill_at is not None and t >= kill_at:
            os.kill(os.getpid(), signal.SIGKILL)          # injected fault: the controller dies
        if state.fresh:
            self._joint_stamp = t
        pose_stamp, p, euler = self._pose
        meas = Measurements(t, pose_stamp, p, euler, self._joint_stamp, state.q_joint_rad)
        try:
            cmd = checked_commands(self.controller.step(t, meas))
        except Exception as exc:   # noqa: BLE001 - a controller's error ends its flight, reported
            self._fail(failure_of(exc))
            return
        if self.steps == 0:
            self.restart_accounts()     # the run's accounts start with the first answer
        pack = self.mav.pack if answer else self.mav.encode
        datagrams = []
        if not self.realtime and k % round(self.cfg.conditions.control_rate_hz) == 0:
            datagrams.append(pack(self.mav.heartbeat(vehicle=False)))   # 1 Hz of sim time
        if self.telemetry and not self.realtime:
            datagrams += self._telemetry(k, pack)          # lockstep: part of the answer
        datagrams.append(pack(self.mav.actuator_controls(
            k * self.dt_us, cmd.rotor_thrust_n, self.wire.thrust_full_scale_n)))
        frames = self.joints.encode_torque(JointTorque(k, cmd.joint_torque_nm, 0))
        self._cache = (state.tick, datagrams, frames)
        if answer:
            self.transmit(datagrams, frames)
            if self.telemetry and self.realtime:     # real time: after the commands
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
        self.cpu = pin_to_cpu("controller", self.wire.instance, self.wire.cpu_affinity)
        fds = [self.udp, self.bus]
        next_heartbeat = 0.0
        while not self.finished:
            now = time.monotonic()
            if now >= next_heartbeat and (self.realtime or self.steps == 0):
                # 1 Hz of wall time; in lockstep only until the first tick (then on sim time)
                self.udp.send(self.mav.pack(self.mav.heartbeat(vehicle=False)))
                next_heartbeat = now + 1.0
            until, poll_from = self._wait_window()
            if not self.realtime and self.steps > 0:     # lockstep: the simulator's step
                ready = wait_readable_spin_first(fds, until, self.wire.lockstep_spin_s)
            else:
                ready = wait_readable(fds, until, poll_from)
            now = time.monotonic()
            if ready:
                if self.receive():            # only the simulator's own messages count
                    last_rx = now
                self._serve_pending()
            if last_rx is None and now - started > STARTUP_TIMEOUT_S:
                raise SimulatorSilent(f"no data from the simulator within {STARTUP_TIMEOUT_S} s")
            elif last_rx is not None and now - last_rx > self.wire.peer_timeout_s:
                if self.receive():            # a last look first: a process stopped and
                    last_rx = now            # continued between its wait and its clock
                    self._serve_pending()    # has the simulator's data waiting
                    continue
                raise SimulatorSilent(f"the simulator has been silent for "
                                      f"{self.wire.peer_timeout_s} s (last data at tick "
                                      f"{self._tick_base + (self._last_tick16 or 0)})")
        if self.failure is None:
            self._linger()
        return self.report()

    def _wait_window(self) -> tuple[float, float]:
        """(until, poll_from) of the next wait, perf_counter clock: asleep at most 0.2 s.
        Real time: polling from `realtime_spin_s` before the next tick's data is due (a
        tick after the last one came) until a tick after that. (Lockstep polls for
        `lockstep_spin_s` first instead: `serve`.)"""
        now = time.perf_counter()
        until = now + min(0.2, self.wire.peer_timeout_s / 4)
        spin = self.wire.realtime_spin_s
        if self.realtime and spin > 0 and self.joint_arrivals:
            due = self.joint_arrivals[-1] + self.dt
            if now < due + self.dt:
                return min(until, due + self.dt), due - spin
        return until, until

    def _linger(self, seconds: float = 0.2) -> None:
        """After EndOfRun: read what is still on its way (the repeats), then stop."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            if select.select([self.udp, self.bus], [], [], left)[0]:
                self.receive()

    def report(self) -> dict:
        return {"steps": self.steps, "skipped_ticks": self.skipped_ticks,
                "rates_hz": {"pose": rate_hz(self.pose_arrivals),
                             "joint_state": rate_hz(self.joint_arrivals)},
                "forged_end_of_run": self.forged_end_of_run, **self.accounts()}
