"""The simulator process: plant + sensors on one side of the wire (`quadarm-sitl sim`).

At tick k the simulator emits the tick's sensor data (MAVLink pose on pose ticks,
JointState A/B/C every tick). Lockstep (firmware_iface/SPEC.md): sim time advances only
when the controller's answer to tick k (HIL_ACTUATOR_CONTROLS with time_usec = k * dt and
JointTorque A/B/C with Tick = k mod 65536) is in; time-outs bring re-sends, and after
`lockstep_max_resends` the controller is taken as lost. Real time: ticks are paced by the
wall clock and the newest answer is held. In both, commands `stale_after_s` old engage the
failsafe, which is flown for `failsafe_hold_s` before the run ends.
"""

from __future__ import annotations

import os
import select
import signal
import time
from dataclasses import dataclass, field

import numpy as np

from quadarm_iface.joint_bus import (FrameAssembler, JointBusCodec, JointState, TICK_MODULO,
                                     drain_bus, new_bus_counts, read_frames, ticks_ahead)
from quadarm_iface.mavlink_wire import MavlinkCodec, NedConversion, internals_from
from quadarm_iface.types import Commands, Measurements

from quadarm_sitl.config import RunConfig
from quadarm_sitl.wire.faults import FaultyOutput
from quadarm_sitl.flight.inproc import build_plant_and_sensors, desired_for_truth
from quadarm_sitl.config.wire import WireConfig
from quadarm_sitl.wire.links import UdpLink, open_joint_bus
from quadarm_sitl.flight.metrics import FlightMetrics
from quadarm_sitl.wire.realtime import pin_to_cpu, wait_readable
from quadarm_sitl.flightlog.recorder import FlightRecorder


TELEMETRY_GRACE_S = 0.001     # real time: how long the telemetry may trail the commands


@dataclass
class LockstepStats:
    ticks: int = 0
    stalls: int = 0              # ticks that needed at least one re-send
    resends: int = 0
    missed: int = 0              # ticks that went on with held commands
    failsafe_ticks: int = 0
    latency_s: list = field(default_factory=list)

    def as_dict(self) -> dict:
        pct = percentiles(np.asarray(self.latency_s) * 1e3)
        return {"ticks": self.ticks, "stalls": self.stalls, "resends": self.resends,
                "missed": self.missed,
                "failsafe_ticks": self.failsafe_ticks, "reply_latency_ms": pct}


class Simulator:
    def __init__(self, cfg: RunConfig, wire: WireConfig, can_interface: str,
                 recorder: FlightRecorder | None = None):
        self.cfg, self.wire = cfg, wire
        self.recorder = recorder
        # the log's view of the joint bus: a second node on it, as a sniffer would be
        self.sniffer = open_joint_bus(wire, can_interface) if recorder else None
        self._tick = 0         # the tick being flown (log time of what has no stamp)
        ids = wire.ids
        self.plant, self.sensors = build_plant_and_sensors(cfg)
        self.desired = desired_for_truth(cfg, self.plant)
        self.metrics = FlightMetrics(cfg.divergence)
        self.dt = 1.0 / cfg.conditions.control_rate_hz
        self.dt_us = round(self.dt * 1e6)
        self.outputs = {}
        self.udp = UdpLink(wire.host, wire.sim_port, wire.controller_port, (wire.gcs_port,),
                           faults=lambda send: self._faulty("udp.sim_to_controller", send))
        self.bus = open_joint_bus(wire, can_interface)
        self.can_out = self._faulty("can.sim_to_controller", self.bus.send)
        self.mav = MavlinkCodec(ids.sim_system, ids.sim_component,
                                (ids.controller_system, ids.controller_component),
                                ("HIL_ACTUATOR_CONTROLS", "DEBUG_FLOAT_ARRAY"),
                                signing_key=wire.signing_key, link_id=1)
        self.joints = JointBusCodec()
        self.torques = FrameAssembler("torque")
        self.ned = NedConversion(wire.world_frame)
        self.stats = LockstepStats()
        self.can_counts = new_bus_counts()
        self.sniffer_counts = new_bus_counts()    # the log's node: only `unreadable` is used
        # answers to ticks up to a second old are late but real (re-sends, delays); frames
        # for older ticks, or for ticks not yet flown, are out of the window and dropped
        self.late_window_ticks = round(cfg.conditions.control_rate_hz)
        self._rotor = {}       # tick -> rotor thrusts
        self._torque = {}      # tick mod 65536 -> joint torques
        self._internals = {}   # tick -> the controller's internals (telemetry)
        self._sent_wall = {}   # tick -> wall time its data went out (real time)
        self._peer_lost = False
        self.tick_starts = []
        self.arrivals = {"actuator_controls": [], "joint_torque": []}   # wall times
        self.sensor_faults = {"pose_samples_dropped": 0, "joint_ticks_held": 0}
        self.input_checks = {"nonfinite_setpoints": 0, "saturated_setpoints": 0,
                             "saturated_commands": 0}
        self._held_q = None
        self.max_command_age_s = 0.0
        self.failsafe = None
        self.stop_requested = None   # set (to a signal name) by a signal handler
        self.cpu = None              # the CPU this process is pinned to (or None)
        self._mavlink_to_log = []    # (t_s, topic, message): logged off the critical path
        self.interrupted = None

    # -- sending ---------------------------------------------------------------
    def _tick_messages(self, k: int, truth, meas, pose_new: bool, pose_count: int,
                       joint_new: bool, end: bool = False):
        messages = []
        if pose_new:
            ms = round(k * self.dt * 1e3)
            messages.append(self.mav.attitude(
                ms, self.ned.euler_to_ned(meas.euler_zyx_rad),
                self.ned.body_rate_to_frd(truth.omega_body_rad_s)))
            messages.append(self.mav.local_position(
                ms, self.ned.position_to_ned(meas.p_world_m),
                self.ned.position_to_ned(truth.v_world_m_s)))
        if not end and k % round(self.cfg.conditions.control_rate_hz) == 0:
            messages.append(self.mav.heartbeat(vehicle=True))
        datagrams = [self.mav.pack(m) for m in messages]
        if self.recorder:
            for m in messages:
                self._mavlink_to_log.append((k * self.dt, "/mavlink/sim_to_controller", m))
        frames = self.joints.encode_state(JointState(k, meas.q_joint_rad, pose_count,
                                                     joint_new, end))
        return datagrams, frames

    def _send(self, datagrams, frames) -> None:
        for d in datagrams:
            self.udp.send(d)
        for f in frames:
            self.can_out(f)
            self.can_counts["sent"] += 1

    # -- receiving -------------------------------------------------------------
    def _drain(self) -> None:
        for data, _addr in self.udp.recv_all():
            for m in self.mav.parse(data):
                kind = m.get_type()
                tick, rem = (divmod(m.time_usec, self.dt_us) if kind != "HEARTBEAT"
                             else (self._tick, 0))
                if self.recorder and self._tick >= 0:
                    self._mavlink_to_log.append((tick * self.dt, "/mavlink/controller_to_sim", m))
                if rem != 0:
                    continue
                if kind == "HIL_ACTUATOR_CONTROLS":
                    self.arrivals["actuator_controls"].append(time.perf_counter())
                    self._rotor[tick] = self._checked_setpoints(m.controls[:4])
                elif kind == "DEBUG_FLOAT_ARRAY" and m.name == "CTRL":
                    self._internals[tick] = internals_from(m)
        for done in drain_bus(self.bus, self.joints, self.torques, self.can_counts,
                              self._torque_in_window):
            self.arrivals["joint_torque"].append(time.perf_counter())
            self._torque[done.tick] = done.joint_torque_nm

    def _tick_flown(self, tick16: int) -> int | None:
        """The tick a frame's 16-bit Tick names when it is one flown: this one, or one at
        most `late_window_ticks` older (SPEC.md); None for any other."""
        ahead = ticks_ahead(tick16, self._tick % TICK_MODULO)
        if -self.late_window_ticks <= ahead <= 0 and self._tick + ahead >= 0:
            return self._tick + ahead
        return None

    def _torque_in_window(self, tick16: int) -> bool:
        """A JointTorque frame answers a tick flown (late answers to re-sends included)."""
        return self._tick_flown(tick16) is not None

    def _checked_setpoints(self, controls) -> np.ndarray:
        """Rotor setpoints from HIL_ACTUATOR_CONTROLS: outside [-1, 1] saturated and counted;
        NaN or inf counted and kept as NaN, which engages the failsafe."""
        c = np.asarray(controls, float)
        if not np.all(np.isfinite(c)):
            self.input_checks["nonfinite_setpoints"] += 1
            return np.full(4, np.nan)
        if np.any(np.abs(c) > 1.0):
            self.input_checks["saturated_setpoints"] += 1
            c = np.clip(c, -1.0, 1.0)
        return c * self.wire.thrust_full_scale_n

    def _saturate(self, cmd: Commands) -> Commands:
        """The configured vehicle limits (thrust per rotor, joint torque), counted."""
        r, a = self.cfg.vehicle.rotors, self.cfg.vehicle.arm
        f = np.clip(cmd.rotor_thrust_n, r.thrust_min_n, r.thrust_max_n)
        tau = np.clip(cmd.joint_torque_nm, -a.joint_torque_limit_nm, a.joint_torque_limit_nm)
        if not (np.array_equal(f, cmd.rotor_thrust_n) and np.array_equal(tau, cmd.joint_torque_nm)):
            self.input_checks["saturated_commands"] += 1
            return Commands(f, tau)
        return cmd

    def _faulty(self, stream: str, send) -> FaultyOutput:
        out = FaultyOutput(self.cfg.faults.stream(stream), send, self.cfg.seed, stream,
                           self._on_fault)
        self.outputs[stream] = out
        return out

    def _on_fault(self, stream: str, kind: str) -> None:
        if self.recorder and self._tick >= 0:
            self.recorder.event(self._tick * self.dt, "fault", stream=stream, kind=kind)

    def _sensor_dropout(self, t: float, pose_new: bool, joint_new: bool, meas):
        """Injected sensor dropout: no pose is sent; joints go out held (JointFresh = 0)."""
        f = self.cfg.faults
        if f.pose_dropout_s and f.pose_dropout_s[0] <= t < f.pose_dropout_s[1] and pose_new:
            self.sensor_faults["pose_samples_dropped"] += 1
            self._on_fault("sensor.pose", "dropout")
            pose_new = False
        if f.joint_dropout_s and f.joint_dropout_s[0] <= t < f.joint_dropout_s[1]:
            if self._held_q is None:
                self._held_q = meas.q_joint_rad
            self.sensor_faults["joint_ticks_held"] += 1
            meas = Measurements(meas.t_s, meas.pose_stamp_s, meas.p_world_m, meas.euler_zyx_rad,
                                meas.joint_stamp_s, self._held_q)
            joint_new = False
        else:
            self._held_q = None
        return pose_new, joint_new, meas

    def _log_tick(self, log_later: tuple, k: int, t: float, truth, x_e_d, x_e_d_dot) -> tuple:
        """Log the last tick's answer (`log_later`) and this tick's truth; returns the
        empty `log_later`."""
        self._log_answer(*log_later)
        self.recorder.truth(k, t, truth, self.plant.frame_tree, x_e_d, x_e_d_dot)
        return (None,)

    def _log_answer(self, t, cmd=None, source=None, answered=None, internals=None) -> None:
        """Log the MAVLink messages of the wire since the last call, a tick's applied
        commands and the answer's telemetry (`t` None: none), and what the sniffer saw."""
        for record in self._mavlink_to_log:
            self.recorder.mavlink(*record)
        self._mavlink_to_log.clear()
        if t is None:
            return
        self.recorder.commands(t, cmd, source)
        if internals is not None:
            self.recorder.internals(answered * self.dt, internals)
        self._sniff()

    def _sniff(self) -> None:
        """Log every frame the sniffer node saw: a frame of ours for a recent tick at that
        tick's sim time, anything else (EndOfRun, foreign, out of the window) at the sim
        time of the tick being flown."""
        for frame in read_frames(self.sniffer, self.sniffer_counts):
            decoded = self.joints.decode(frame)
            k = self._tick
            if decoded is not None and not decoded[2].get("EndOfRun"):
                k = self._tick_flown(decoded[1])
                k = self._tick if k is None else k
            self.recorder.can_frame(max(k, 0) * self.dt, frame, decoded)

    def _reply(self, k: int):
        """Lockstep: the complete answer to tick k (controls, torques, and telemetry)."""
        tick16 = k % TICK_MODULO
        if k in self._rotor and tick16 in self._torque and \
                (k in self._internals or not self.wire.telemetry):
            return Commands(self._rotor.pop(k), self._torque.pop(tick16))
        return None

    def _wait_reply(self, k: int, resend, t_sent: float) -> Commands | None:
        """Lockstep: the answer to tick k, re-sending the tick's data on time-outs.

        After `lockstep_max_resends` the controller is taken as lost: later ticks look
        for an answer once, without waiting, until one arrives again.
        """
        w = self.wire
        deadline = t_sent + w.lockstep_timeout_s      # t_sent: when the tick's data went out
        resends = 0
        fds = [self.udp, self.bus]
        while True:
            self._drain()
            reply = self._reply(k)
            if reply is not None:
                self.stats.latency_s.append(time.perf_counter() - t_sent)
                self._peer_lost = False
                return reply
            if self._peer_lost:
                return None
            now = time.perf_counter()
            if now >= deadline:
                if resends >= w.lockstep_max_resends:
                    self._peer_lost = True
                    return None
                resends += 1
                self.stats.resends += 1
                if resends == 1:
                    self.stats.stalls += 1
                resend()
                deadline = now + w.lockstep_timeout_s
            # with a CPU of its own the simulator polls: no wake-up to wait for
            wait_readable(fds, deadline, now if self.cpu is not None else deadline)

    def _newest_reply(self) -> tuple[int | None, Commands | None]:
        """Real time: the newest complete answer (any tick), older ones discarded."""
        self._drain()
        ticks = [k for k in self._rotor if k % TICK_MODULO in self._torque]
        if not ticks:
            return None, None
        k = max(ticks)
        sent = self._sent_wall.pop(k, None)
        if sent is not None:
            self.stats.latency_s.append(time.perf_counter() - sent)
        reply = Commands(self._rotor[k], self._torque[k % TICK_MODULO])
        for old in [t for t in self._rotor if t <= k]:
            del self._rotor[old]
        for old in [t for t in self._torque if (k - t) % TICK_MODULO < TICK_MODULO // 2]:
            del self._torque[old]
        for old in [t for t in self._sent_wall if t < k]:
            del self._sent_wall[old]
        for old in [t for t in self._internals if t < k]:
            del self._internals[old]
        return k, reply

    def _serve_until(self, until: float, poll_from: float, done=lambda: False) -> None:
        """Real time: read arrivals until `done()` or the clock (perf_counter) reaches
        `until`, asleep in select() before `poll_from` and polling after it."""
        while not done() and time.perf_counter() < until:
            wait_readable([self.udp, self.bus], until, poll_from)
            self._drain()

    def _poll_from_now(self, until: float) -> float:
        return time.perf_counter() if self.wire.realtime_spin_s > 0 else until

    def _await_answer(self, k: int, until: float) -> None:
        """Real time: give the answer to tick k until `until` (wall) to arrive, so that a
        prompt controller acts within the tick; a late one is held for the next tick."""
        tick16 = k % TICK_MODULO
        self._serve_until(until, self._poll_from_now(until),
                          lambda: k in self._rotor and tick16 in self._torque)

    def _await_internals(self, k: int, until: float) -> None:
        """Real time: the telemetry of tick k comes after its commands; wait for it a
        little (for the log and the CLIK metrics), polling if so configured."""
        self._serve_until(until, self._poll_from_now(until), lambda: k in self._internals)

    def _pace(self, deadline: float) -> None:
        """Real time: wait for the tick's wall-clock deadline, serving arrivals meanwhile
        (polling for the last `realtime_spin_s`)."""
        self._serve_until(deadline, deadline - self.wire.realtime_spin_s)

    def failsafe_commands(self) -> Commands:
        """Documented failsafe: every rotor at the hover share of the weight, arm limp."""
        weight = self.cfg.vehicle.total_mass_kg * self.cfg.vehicle.gravity_m_s2
        return Commands(np.full(4, weight / 4.0), np.zeros(5))

    # -- the run ---------------------------------------------------------------
    def run(self, mode: str = "lockstep", on_tick=None, trace_path=None) -> dict:
        """Fly the scenario; `mode` is "lockstep" or "realtime"."""
        cfg, w = self.cfg, self.wire
        n_ticks = round(cfg.scenario.duration_s / self.dt)
        realtime = mode == "realtime"
        held = None
        failsafe_end = None
        pose_count = 0
        rec = self.recorder
        self._tick = -1                 # nothing before tick 0 goes into the log
        self.cpu = pin_to_cpu("simulator", w.instance, w.cpu_affinity)
        self._await_controller()
        self.mav.counters.heartbeat = 0     # the accounts start at tick 0 (not the discovery)
        wall0 = time.perf_counter()
        fresh_at = wall0 if realtime else 0.0   # when the last answer came (wall or sim time)
        sim_time = 0.0
        log_later = (None,)             # (t, commands, source, answered tick, internals)
        end_tick = 0                    # the tick after the last one flown: EndOfRun's Tick
        for k in range(n_ticks):
            if self.stop_requested:
                self.interrupted = {"at_s": sim_time, "signal": self.stop_requested}
                break
            t = k * self.dt
            self._tick = k
            if realtime:
                self._pace(wall0 + t)
                self.tick_starts.append(time.perf_counter())
            truth = self.plant.truth()
            meas, pose_new, joint_new = self.sensors.sample(k, truth)
            pose_new, joint_new, meas = self._sensor_dropout(t, pose_new, joint_new, meas)
            pose_count += int(pose_new)
            if cfg.faults.kill_simulator_at_s is not None and t >= cfg.faults.kill_simulator_at_s:
                if rec:
                    rec.event(t, "fault", kind="kill_simulator")
                os.kill(os.getpid(), signal.SIGKILL)
            datagrams, frames = self._tick_messages(k, truth, meas, pose_new, pose_count,
                                                    joint_new)
            self._send(datagrams, frames)
            sent_at = time.perf_counter()
            self.stats.ticks += 1
            x_e_d, x_e_d_dot = self.desired(t)
            # The log of the last tick's answer and of this tick's truth: in lockstep
            # written while the controller works on the answer, in real time after it
            # (so that it does not delay the answer; the tick has time to spare).
            if rec and not realtime:
                log_later = self._log_tick(log_later, k, t, truth, x_e_d, x_e_d_dot)
            if realtime:
                self._sent_wall[k] = sent_at
                self._await_answer(k, wall0 + t + w.realtime_reply_window * self.dt)
                answered, reply = self._newest_reply()
                now = time.perf_counter()
                if reply is not None and w.telemetry:
                    self._await_internals(answered, now + TELEMETRY_GRACE_S)
                if rec:
                    log_later = self._log_tick(log_later, k, t, truth, x_e_d, x_e_d_dot)
            else:
                def resend():
                    self._send(datagrams, frames)
                    if rec:
                        rec.event(t, "resend", tick=k)
                answered, reply = k, self._wait_reply(k, resend, sent_at)
                now = t
            internals = self._internals.pop(answered, None) if reply is not None else None
            if reply is not None and not np.all(np.isfinite(reply.rotor_thrust_n)):
                if self.failsafe is None:
                    self.failsafe = {"engaged_at_s": t, "commands_age_s": 0.0,
                                     "reason": "non-finite rotor setpoint",
                                     "action": "rotors at hover share, joint torques zero"}
                    failsafe_end = t + w.failsafe_hold_s
                    if rec:
                        rec.event(t, "failsafe", **self.failsafe)
                reply = None
            if reply is not None:
                held, fresh_at = reply, now
            else:
                self.stats.missed += 1
            self.max_command_age_s = max(self.max_command_age_s, now - fresh_at)
            if self.failsafe is None and now - fresh_at >= w.stale_after_s:
                self.failsafe = {"engaged_at_s": t, "commands_age_s": now - fresh_at,
                                 "reason": "controller commands stale",
                                 "action": "rotors at hover share, joint torques zero"}
                failsafe_end = t + w.failsafe_hold_s
                if rec:
                    rec.event(t, "failsafe", **self.failsafe)
            if self.failsafe is not None:
                cmd, source = self.failsafe_commands(), "failsafe"
                self.stats.failsafe_ticks += 1
            elif held is None:
                cmd, source = self.failsafe_commands(), "failsafe"
            else:
                cmd, source = self._saturate(held), ("controller" if reply is not None else "held")
            clik_error = None if internals is None else np.asarray(internals["clik_error"])
            log_later = (t, cmd, source, answered, internals)
            end_tick = k + 1
            if not self.metrics.record(truth, x_e_d, clik_error, cmd):
                sim_time = t
                break
            self.plant.step(cmd.rotor_thrust_n, cmd.joint_torque_nm, self.dt)
            sim_time = t + self.dt
            if on_tick:
                on_tick(k, n_ticks)
            if failsafe_end is not None and sim_time >= failsafe_end:
                break
        wall = time.perf_counter() - wall0
        if rec:
            self._log_answer(*log_later)
        self._tick = end_tick           # an early end is stamped where it happened
        self._end_of_run(end_tick)
        # What is still on its way (an answer to a re-send, the last frames) is counted
        # as received, not as lost, and logged.
        end = time.perf_counter() + 0.05
        while time.perf_counter() < end:
            self._drain()
            if rec:
                self._sniff()
            time.sleep(0.005)
        if rec:
            self._log_answer(None)
        if trace_path:
            self.metrics.save_trace(trace_path)
        if self.failsafe is not None and self.metrics.diverged_at_s is None:
            self.metrics.diverged_at_s = self.failsafe["engaged_at_s"]
            self.metrics.divergence_reason = "failsafe: " + self.failsafe["reason"]
        summary = self.metrics.summary(sim_time, wall, cfg.to_dict())
        summary["mode"] = mode
        summary["wire"] = self.wire_report(realtime)
        summary["failsafe"] = self.failsafe
        summary["interrupted"] = self.interrupted
        return summary

    def _await_controller(self, timeout_s: float = 120.0) -> None:
        """Start tick 0 once the controller's HEARTBEAT is heard (or after timeout_s)."""
        end = time.perf_counter() + timeout_s
        while self.mav.counters.heartbeat == 0 and time.perf_counter() < end:
            select.select([self.udp], [], [], 0.1)
            self._drain()

    def _end_of_run(self, k: int) -> None:
        truth = self.plant.truth()
        meas, _, _ = self.sensors.sample(k, truth)
        _, frames = self._tick_messages(k, truth, meas, False, 0, False, end=True)
        for _ in range(3):         # three times, in case one is lost
            self._send([], frames)

    def wire_report(self, realtime: bool = False) -> dict:
        """This side's counters (merged with the controller's into streams by the run)."""
        return {"simulator": {"mavlink": self.mav.counters.as_dict(), "can": dict(self.can_counts),
                              "foreign_datagrams": self.udp.foreign,
                              "datagrams_sent": self.udp.sent, "cpu": self.cpu,
                              "faults_injected": {k: o.counts for k, o in self.outputs.items()},
                              "sensor_faults": dict(self.sensor_faults),
                              "input_checks": dict(self.input_checks)},
                "max_command_age_s": self.max_command_age_s,
                "lockstep": self.stats.as_dict(),
                **({"realtime": self._realtime_report()} if realtime else {})}

    def close(self) -> None:
        for out in self.outputs.values():
            out.close()
        self.udp.close()
        self.bus.shutdown()
        if self.sniffer is not None:
            self.sniffer.shutdown()

    def _realtime_report(self) -> dict:
        starts = np.asarray(self.tick_starts)
        periods = np.diff(starts) * 1e3
        lateness = (starts - starts[0] - np.arange(len(starts)) * self.dt) if len(starts) else starts
        return {
            "tick_period_ms": percentiles(periods),
            "deadline_misses": int(np.sum(lateness > self.dt)),
            "deadline_miss_pct": float(100 * np.mean(lateness > self.dt)) if len(starts) else 0.0,
            "rates_hz": {name: rate_hz(times) for name, times in self.arrivals.items()},
        }


def percentiles(values_ms) -> dict:
    v = np.asarray(values_ms, float)
    if not v.size:
        return {}
    return {f"p{p}": float(np.percentile(v, p)) for p in (50, 90, 99)} | {"max": float(v.max())}


def rate_hz(times_s) -> float | None:
    """Mean arrival rate over a series of wall-clock arrival times."""
    if len(times_s) < 2:
        return None
    return (len(times_s) - 1) / (times_s[-1] - times_s[0])

