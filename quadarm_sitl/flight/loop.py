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

Each part has one job: the link schedules and exchanges (lockstep waits, real time paces),
`Failsafe` decides which commands fly, `SensorFaults` injects sensor dropouts,
`FlightMetrics` measures, the recorder logs, `TickLoop.run` puts them in order and reports.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from quadarm_iface.controller import internals_of
from quadarm_iface.mavlink_wire import in_layout
from quadarm_iface.types import Commands, Measurements

from quadarm_sitl.config import RunConfig
from quadarm_sitl.flight.inputs import build_plant_and_sensors, desired_for_truth
from quadarm_sitl.flight.metrics import FlightMetrics


@dataclass(frozen=True)
class Answer:
    """What the link brought back for a tick: the commands of the tick they answer (None
    when no answer came in time) and the controller's internals of that step."""
    tick: int | None = None
    commands: Commands | None = None
    internals: dict | None = None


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


class InProcessLink:
    """The controller in this process: stepped at once with the tick's measurements."""
    mode = "inproc"
    log_while_waiting = True

    def __init__(self, controller):
        self.controller = controller
        self._meas = None

    def start(self) -> None:
        pass

    def begin_tick(self, k: int, t: float) -> None:
        pass

    def send(self, k, truth, meas, pose_new, pose_count, joint_new) -> None:
        self._meas = meas

    def answer(self, k: int) -> Answer:
        cmd = self.controller.step(self._meas.t_s, self._meas)
        return Answer(k, cmd, in_layout(internals_of(self.controller)))

    def now(self, t: float) -> float:
        return t

    def end(self, end_tick, truth, meas) -> None:
        pass

    def log_traffic(self, recorder) -> None:
        pass

    def report(self, failsafe, sensor_faults) -> dict | None:
        return None                # no wire: nothing to account for


class Failsafe:
    """Which commands fly (SPEC.md, staleness and failsafe): the controller's, saturated to
    the vehicle's limits; the last ones held while none is new; hover share and a limp arm
    once they are `stale_after_s` old or a rotor setpoint is not finite, flown for
    `hold_s` before the run ends."""

    def __init__(self, cfg: RunConfig, start_clock: float, recorder=None):
        v = cfg.vehicle
        self.stale_after_s, self.hold_s = cfg.wire.stale_after_s, cfg.wire.failsafe_hold_s
        weight = v.total_mass_kg * v.gravity_m_s2
        self.hover = Commands(np.full(4, weight / 4.0), np.zeros(5))
        self.thrust_range = (v.rotors.thrust_min_n, v.rotors.thrust_max_n)
        self.torque_limit = v.arm.joint_torque_limit_nm
        self.recorder = recorder
        self.engaged: dict | None = None
        self.ends_at: float | None = None
        self.held: Commands | None = None
        self.fresh_at = start_clock        # when the last answer came (sim or wall time)
        self.missed = 0                    # ticks without a new answer
        self.failsafe_ticks = 0
        self.saturated_commands = 0
        self.max_command_age_s = 0.0

    def _engage(self, t: float, age_s: float, reason: str) -> None:
        self.engaged = {"engaged_at_s": t, "commands_age_s": age_s, "reason": reason,
                        "action": "rotors at hover share, joint torques zero"}
        self.ends_at = t + self.hold_s
        if self.recorder:
            self.recorder.event(t, "failsafe", **self.engaged)

    def saturate(self, cmd: Commands) -> Commands:
        """The vehicle's limits (thrust per rotor, joint torque), counted."""
        f = np.clip(cmd.rotor_thrust_n, *self.thrust_range)
        tau = np.clip(cmd.joint_torque_nm, -self.torque_limit, self.torque_limit)
        if np.array_equal(f, cmd.rotor_thrust_n) and np.array_equal(tau, cmd.joint_torque_nm):
            return cmd
        self.saturated_commands += 1
        return Commands(f, tau)

    def commands(self, t: float, now: float, new: Commands | None) -> tuple[Commands, str]:
        """The commands flown at tick time t (`now` on the staleness clock) and their
        source: "controller", "held" or "failsafe"."""
        if new is not None and not np.all(np.isfinite(new.rotor_thrust_n)):
            if self.engaged is None:
                self._engage(t, 0.0, "non-finite rotor setpoint")
            new = None
        if new is not None:
            self.held, self.fresh_at = new, now
        else:
            self.missed += 1
        age = now - self.fresh_at
        self.max_command_age_s = max(self.max_command_age_s, age)
        if self.engaged is None and age >= self.stale_after_s:
            self._engage(t, age, "controller commands stale")
        if self.engaged is not None:
            self.failsafe_ticks += 1
            return self.hover, "failsafe"
        if self.held is None:
            return self.hover, "failsafe"
        return self.saturate(self.held), ("controller" if new is not None else "held")


class SensorFaults:
    """Injected sensor dropouts ([faults] sensor.*): no pose sample is sent in the pose
    window; joints go out held (JointFresh = 0) in the joint window; counted."""

    def __init__(self, cfg: RunConfig, on_fault: Callable[[str, str], None]):
        self.pose_window = cfg.faults.pose_dropout_s
        self.joint_window = cfg.faults.joint_dropout_s
        self.on_fault = on_fault
        self.counts = {"pose_samples_dropped": 0, "joint_ticks_held": 0}
        self._held_q = None

    def apply(self, t: float, meas: Measurements, pose_new: bool, joint_new: bool):
        w = self.pose_window
        if w and w[0] <= t < w[1] and pose_new:
            self.counts["pose_samples_dropped"] += 1
            self.on_fault("sensor.pose", "dropout")
            pose_new = False
        w = self.joint_window
        if w and w[0] <= t < w[1]:
            if self._held_q is None:
                self._held_q = meas.q_joint_rad
            self.counts["joint_ticks_held"] += 1
            meas = Measurements(meas.t_s, meas.pose_stamp_s, meas.p_world_m, meas.euler_zyx_rad,
                                meas.joint_stamp_s, self._held_q)
            joint_new = False
        else:
            self._held_q = None
        return meas, pose_new, joint_new


@dataclass(frozen=True)
class TickRecord:
    """One tick's outcome, for the flight log: the commands flown, their source, and the
    answer's internals (stamped at the tick they answer)."""
    t_s: float
    commands: Commands
    source: str
    answered: int | None
    internals: dict | None


class TickLoop:
    def __init__(self, cfg: RunConfig, link: ControllerLink, recorder=None,
                 stop_requested: Callable[[], str | None] | None = None,
                 on_tick: Callable[[int, int], None] | None = None):
        self.cfg, self.link, self.recorder = cfg, link, recorder
        self.stop_requested = stop_requested or (lambda: None)
        self.on_tick = on_tick
        self.plant, self.sensors = build_plant_and_sensors(cfg)
        self.desired = desired_for_truth(cfg, self.plant)
        self.metrics = FlightMetrics(cfg.divergence)
        self.dt = 1.0 / cfg.conditions.control_rate_hz
        self.sensor_faults = SensorFaults(cfg, self.on_fault)
        self.tick = -1                 # the tick being flown (log time of the wire's events)
        self.failsafe: Failsafe | None = None

    def on_fault(self, stream: str, kind: str) -> None:
        if self.recorder and self.tick >= 0:
            self.recorder.event(self.tick * self.dt, "fault", stream=stream, kind=kind)

    def _log(self, record: TickRecord | None, k: int, t: float, truth, x_e_d, x_e_d_dot):
        """The last tick's outcome and this tick's ground truth."""
        self._log_record(record)
        self.recorder.truth(k, t, truth, self.plant.frame_tree, x_e_d, x_e_d_dot)

    def _log_record(self, record: TickRecord | None) -> None:
        self.link.log_traffic(self.recorder)
        if record is None:
            return
        self.recorder.commands(record.t_s, record.commands, record.source)
        if record.internals is not None:
            self.recorder.internals(record.answered * self.dt, record.internals)

    def run(self, trace_path=None) -> dict:
        cfg, link, rec, dt = self.cfg, self.link, self.recorder, self.dt
        n_ticks = round(cfg.scenario.duration_s / dt)
        link.start()
        wall0 = time.perf_counter()
        failsafe = self.failsafe = Failsafe(cfg, link.now(0.0), rec)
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
            meas, pose_new, joint_new = self.sensors.sample(k, truth)
            meas, pose_new, joint_new = self.sensor_faults.apply(t, meas, pose_new, joint_new)
            pose_count += int(pose_new)
            if kill_at is not None and t >= kill_at:
                if rec:
                    rec.event(t, "fault", kind="kill_simulator")
                os.kill(os.getpid(), signal.SIGKILL)       # injected fault: the process dies
            link.send(k, truth, meas, pose_new, pose_count, joint_new)
            x_e_d, x_e_d_dot = self.desired(t)
            if rec and link.log_while_waiting:          # while the controller works
                self._log(record, k, t, truth, x_e_d, x_e_d_dot)
            answer = link.answer(k)
            if rec and not link.log_while_waiting:      # real time: after the answer
                self._log(record, k, t, truth, x_e_d, x_e_d_dot)
            cmd, source = failsafe.commands(t, link.now(t), answer.commands)
            record = TickRecord(t, cmd, source, answer.tick, answer.internals)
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
        if fs.engaged is not None and m.diverged_at_s is None:
            m.diverged_at_s = fs.engaged["engaged_at_s"]
            m.divergence_reason = "failsafe: " + fs.engaged["reason"]
        summary = m.summary(sim_time, wall, self.cfg.to_dict())
        wire = self.link.report(fs, self.sensor_faults)
        if wire is not None:
            summary["mode"] = self.link.mode
            summary["wire"] = wire
        summary["failsafe"] = fs.engaged
        summary["interrupted"] = interrupted
        return summary
