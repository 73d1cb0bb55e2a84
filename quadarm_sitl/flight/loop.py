"""The tick loop: one loop for every run, over a link to the controller.

Tick k at t = k dt: sample the sensors (with any injected sensor fault), hand the tick to
the controller through the link, take its answer, pass it through the failsafe and the
vehicle's limits, record the metrics and the flight log, and integrate the plant over
[t, t + dt] holding the commands. The link is what differs between runs:
- `InProcessLink` (here): the controller object is stepped directly;
- the wire links (quadarm_sitl.wire.sim_links): lockstep and real time over MAVLink and
  the joint bus.
So the in-process flight and the lockstep flight are the same loop by construction; the
lockstep flight differs only by the wire's quantisation.

Each part has one job: the link schedules and exchanges (lockstep waits, real time paces);
`Failsafe` decides which commands fly and `SensorFaults` injects sensor dropouts (both in
quadarm_sitl.flight.failsafe); `FlightMetrics` measures; the recorder logs; `TickLoop.run`
puts them in order and reports.
"""

from __future__ import annotations

import os
import signal
import time
from typing import Callable, NamedTuple, Protocol

import numpy as np

from quadarm_iface.controller import checked_commands, internals_of
from quadarm_iface.telemetry import Internals, loggable
from quadarm_iface.types import Commands, Measurements

from quadarm_sitl.code_version import code_version
from quadarm_sitl.config import RunConfig, config_record
from quadarm_sitl.flight.controllers import ControllerFailure, failure_of
from quadarm_sitl.flight.failsafe import Failsafe, SensorFaults
from quadarm_sitl.flight.inputs import FlightStart, flight_start
from quadarm_sitl.flight.metrics import FlightMetrics
from quadarm_sitl.flight.world_metrics import WorldMetrics


class Answer(NamedTuple):
    """What the link brought back for a tick: the commands of the tick they answer (None
    when no answer came in time) and the controller's internals of that step."""
    tick: int | None = None
    commands: Commands | None = None
    internals: Internals | None = None
    failure: ControllerFailure | None = None   # it raised, or answered no valid commands
    lost: str | None = None        # why the controller was given up (lockstep: it is gone)


NO_ANSWER = Answer()


class ControllerLink(Protocol):
    mode: str                      # "inproc", "lockstep" or "realtime"
    log_while_waiting: bool        # the log of the last tick is written while it waits

    def start(self) -> None: ...
    def begin_tick(self, k: int, t: float) -> None: ...
    def send(self, k: int, truth, meas: Measurements, pose_new: bool, pose_count: int,
             joint_new: bool) -> None: ...
    def answer(self, k: int) -> Answer: ...
    def now(self, t: float) -> float: ...
    def end(self, end_tick: int, truth, meas: Measurements) -> None: ...
    def log_traffic(self, recorder) -> None: ...
    def report(self, failsafe: "Failsafe", sensor_faults: "SensorFaults") -> dict | None: ...
    def health(self) -> dict | None: ...


STATUS_EVERY_S = 1.0       # the flight log's /flight/status: once a second of sim time


class InProcessLink:
    """The controller in this process: stepped at once with the tick's measurements."""
    mode = "inproc"
    log_while_waiting = True

    def __init__(self, controller):
        self.controller = controller
        self._t = 0.0
        self._meas = None

    def start(self) -> None:
        pass

    def begin_tick(self, k: int, t: float) -> None:
        self._t = t                # the tick's time k dt, as the wire's time fields carry it

    def send(self, k, truth, meas, pose_new, pose_count, joint_new) -> None:
        self._meas = meas

    def answer(self, k: int) -> Answer:
        try:
            cmd = checked_commands(self.controller.step(self._t, self._meas))
        except Exception as exc:   # noqa: BLE001 - a controller's error ends its flight, reported
            return Answer(failure=failure_of(exc))
        return Answer(k, cmd, loggable(internals_of(self.controller)))

    def now(self, t: float) -> float:
        return t

    def end(self, end_tick, truth, meas) -> None:
        pass

    def log_traffic(self, recorder) -> None:
        pass

    def report(self, failsafe, sensor_faults) -> dict | None:
        return None                # no wire: nothing to account for

    def health(self) -> dict | None:
        return None


class TickRecord(NamedTuple):
    """One tick's outcome, for the flight log: the commands flown, their source, and the
    answer's internals (stamped at the tick they answer)."""
    t_s: float
    commands: Commands
    source: str
    answered: int | None
    internals: Internals | None


class TickLoop:
    def __init__(self, cfg: RunConfig, link: ControllerLink, recorder=None,
                 stop_requested: Callable[[], str | None] | None = None,
                 on_tick: Callable[[int, int], None] | None = None,
                 start: FlightStart | None = None,
                 on_failure: Callable[[ControllerFailure], None] | None = None):
        self.cfg, self.link, self.recorder = cfg, link, recorder
        self.on_failure = on_failure
        self.stop_requested = stop_requested or (lambda: None)
        self.on_tick = on_tick
        # the plant, its sensors and the reference: the caller's when it built the
        # controller from that reference (one evaluation a tick), else built here
        self.plant, self.sensors, self.reference = flight_start(cfg) if start is None else start
        self.dt = cfg.dt_s
        self.metrics = FlightMetrics(cfg.divergence, cfg.settled, rotors=cfg.vehicle.rotors,
                                     tick_s=self.dt)
        self.world_metrics = (None if self.plant.world is None
                              else WorldMetrics(tick_s=self.dt))
        self.sensor_faults = SensorFaults(cfg, self.on_fault)
        self.tick = -1                 # the tick being flown (log time of the wire's events)
        self.failsafe: Failsafe | None = None
        self.controller_failure: ControllerFailure | None = None
        self.controller_failed_at: float | None = None

    def make_failsafe(self, start_clock: float) -> Failsafe:
        """The run's failsafe, made when the run starts (its clock starts then)."""
        return Failsafe(self.cfg, start_clock, self.recorder)

    def on_fault(self, stream: str, kind: str) -> None:
        if self.recorder and self.tick >= 0:
            self.recorder.fault(self.tick * self.dt, stream, kind)

    def _controller_failed(self, t: float, failure: ControllerFailure) -> None:
        """The flight ends through the failsafe with the reason; the traceback goes to the
        log (event `controller_failed`) and to the caller (stderr with --debug)."""
        if self.controller_failure is not None:
            return
        self.controller_failure, self.controller_failed_at = failure, t
        if self.recorder:
            self.recorder.event(t, "controller_failed", reason=failure.reason,
                                traceback=failure.traceback)
        self.failsafe.engage(t, 0.0, failure.reason)
        if self.on_failure:
            self.on_failure(failure)

    def _log(self, record: TickRecord | None, k: int, t: float, truth, world, x_e_d,
             x_e_d_dot):
        """The last tick's outcome and this tick's ground truth (and world's)."""
        self._log_record(record)
        self.recorder.truth(k, t, truth, self.plant.frame_tree, x_e_d, x_e_d_dot)
        if world is not None:
            self.recorder.world(k, t, world, self.cfg.scenario.world.surface, truth)

    def _log_record(self, record: TickRecord | None) -> None:
        self.link.log_traffic(self.recorder)
        if record is None:
            return
        self.recorder.commands(record.t_s, record.commands, record.source)
        if record.internals is not None:
            self.recorder.internals(record.answered * self.dt, record.internals)
        m = self.metrics
        if m.t_s:                      # what the metrics measured at that tick
            self.recorder.ee_error(record.t_s, m.ee_pos_err_m[-1], m.ee_rot_err_rad[-1])

    def _log_status(self, t: float, wall_s: float, source: str) -> None:
        """/flight/status: the pace, the rotors' limits (the layout's lines), the command
        source and the failsafe, the wire's health since the last one."""
        rotors = self.cfg.vehicle.rotors
        limit = lambda f: float(f) if np.isfinite(f) else None          # noqa: E731
        self.recorder.status(t, {
            "wall_s": wall_s, "rtf": t / wall_s if wall_s > 0 else 0.0,
            "rotor_limit_min_n": limit(rotors.thrust_min_n),
            "rotor_limit_max_n": limit(rotors.thrust_max_n),
            "command_source": source, "failsafe": self.failsafe.engaged is not None,
            "wire": self.link.health()})

    def run(self, trace_path=None) -> dict:
        cfg, link, rec, dt = self.cfg, self.link, self.recorder, self.dt
        n_ticks = round(cfg.scenario.duration_s / dt)
        status_every = max(1, round(STATUS_EVERY_S / dt))
        link.start()
        wall0 = time.perf_counter()
        failsafe = self.failsafe = self.make_failsafe(link.now(0.0))
        kill_at = cfg.faults.kill_simulator_at_s
        pose_count, end_tick, sim_time = 0, 0, 0.0
        record, interrupted = None, None
        for k in range(n_ticks):
            if (stop := self.stop_requested()):
                interrupted = {"at_s": sim_time, "signal": stop}
                break
            t = k * dt
            self.tick = k
            link.begin_tick(k, t)
            truth = self.plant.truth()
            self.plant.begin_world_step()              # the gusts' draw for this tick
            world = self.plant.world_state()           # None in still air
            if world is not None:
                self.world_metrics.record(world)
            meas, pose_new, joint_new = self.sensors.sample(k, truth)
            meas, pose_new, joint_new = self.sensor_faults.apply(t, meas, pose_new, joint_new)
            pose_count += int(pose_new)
            if kill_at is not None and t >= kill_at:
                if rec:
                    rec.event(t, "fault", kind="kill_simulator")
                os.kill(os.getpid(), signal.SIGKILL)       # injected fault: the process dies
            link.send(k, truth, meas, pose_new, pose_count, joint_new)
            x_e_d, x_e_d_dot = self.reference(t)
            if rec and link.log_while_waiting:          # while the controller works
                self._log(record, k, t, truth, world, x_e_d, x_e_d_dot)
            answer = link.answer(k)
            if rec and not link.log_while_waiting:      # real time: after the answer
                self._log(record, k, t, truth, world, x_e_d, x_e_d_dot)
            if answer.failure is not None:
                self._controller_failed(t, answer.failure)
            if answer.lost is not None:
                failsafe.engage(t, link.now(t) - failsafe.fresh_at,
                                f"the controller is lost: {answer.lost}")
            cmd, source = failsafe.commands(t, link.now(t), answer.commands)
            record = TickRecord(t, cmd, source, answer.tick, answer.internals)
            if rec and k % status_every == 0:
                self._log_status(t, time.perf_counter() - wall0, source)
            end_tick = k + 1
            clik = None if answer.internals is None else answer.internals.get("clik_error")
            if not self.metrics.record(truth, x_e_d, None if clik is None else np.asarray(clik),
                                       cmd):
                sim_time = t
                break
            self.plant.step(cmd.rotor_thrust_n, cmd.joint_torque_nm, dt)
            sim_time = t + dt
            if self.on_tick:
                self.on_tick(k, n_ticks)
            if failsafe.ends_at is not None and sim_time >= failsafe.ends_at:
                break
        wall = time.perf_counter() - wall0
        if rec:
            self._log_record(record)
        self.tick = end_tick           # an early end is stamped where it happened
        truth = self.plant.truth()
        link.end(end_tick, truth, self.sensors.sample(end_tick, truth)[0])
        if trace_path:
            self.metrics.save_trace(trace_path)
        return self._summary(sim_time, wall, interrupted)

    def _summary(self, sim_time: float, wall: float, interrupted) -> dict:
        fs, m = self.failsafe, self.metrics
        if fs.engaged is not None:
            m.failsafe_ended(fs.engaged["engaged_at_s"], fs.engaged["reason"])
        summary = m.summary(sim_time, wall, config_record(self.cfg))
        summary["code"] = code_version()      # which code flew (quadarm_sitl.code_version)
        summary["world"] = None if self.world_metrics is None else self.world_metrics.summary()
        wire = self.link.report(fs, self.sensor_faults)
        if wire is not None:
            summary["mode"] = self.link.mode
            summary["wire"] = wire
        summary["failsafe"] = fs.engaged
        failure = self.controller_failure
        summary["controller_failed"] = None if failure is None else {
            "at_s": self.controller_failed_at, "reason": failure.reason}
        summary["interrupted"] = interrupted
        return summary
