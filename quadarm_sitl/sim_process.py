"""The simulator process: plant + sensors on one side of the wire (`quadarm-sitl sim`).

Lockstep rule (docs/wire-spec.md): at tick k the simulator emits the tick's sensor data
(MAVLink pose on pose ticks, JointState A/B/C every tick), then advances sim time only when
the controller's reply for tick k (HIL_ACTUATOR_CONTROLS with time_usec = k * dt, and
JointTorque A/B/C with Tick = k mod 65536) has arrived. After `lockstep_timeout_s` of wall
time without it, the tick's data are sent again; after `lockstep_max_resends` the tick
goes on with the last commands held, and commands older than `stale_after_s` of sim time
trigger the failsafe, which ends the run.
"""

from __future__ import annotations

import select
import time
from dataclasses import dataclass, field

import numpy as np

from quadarm_iface.joint_bus import (FrameAssembler, JointBusCodec, JointState, TICK_MODULO,
                                     drain_bus)
from quadarm_iface.mavlink_wire import MavlinkCodec, MavlinkIds, NedConversion
from quadarm_iface.types import Commands

from .config import RunConfig
from .inproc import build_plant_and_sensors, desired_for_truth
from .links import UdpLink, WireConfig, open_joint_bus
from .metrics import FlightMetrics


@dataclass
class LockstepStats:
    ticks: int = 0
    stalls: int = 0              # ticks that needed at least one re-send
    resends: int = 0
    missed: int = 0              # ticks that went on with held commands
    late_replies: int = 0        # replies for a tick already passed
    latency_s: list = field(default_factory=list)

    def as_dict(self) -> dict:
        lat = np.asarray(self.latency_s) * 1e3
        pct = ({f"p{p}": float(np.percentile(lat, p)) for p in (50, 90, 99)}
               | {"max": float(lat.max())}) if lat.size else {}
        return {"ticks": self.ticks, "stalls": self.stalls, "resends": self.resends,
                "missed": self.missed, "late_replies": self.late_replies,
                "reply_latency_ms": pct}


class Simulator:
    def __init__(self, cfg: RunConfig, wire: WireConfig, can_interface: str,
                 ids: MavlinkIds = MavlinkIds()):
        self.cfg, self.wire = cfg, wire
        self.plant, self.sensors = build_plant_and_sensors(cfg)
        self.desired = desired_for_truth(cfg, self.plant)
        self.metrics = FlightMetrics(cfg.divergence)
        self.dt = 1.0 / cfg.conditions.control_rate_hz
        self.dt_us = round(self.dt * 1e6)
        self.udp = UdpLink(wire.host, wire.sim_port, wire.controller_port, (wire.gcs_port,))
        self.bus = open_joint_bus(wire, can_interface)
        self.mav = MavlinkCodec(ids.sim_system, ids.sim_component,
                                (ids.controller_system, ids.controller_component),
                                ("HIL_ACTUATOR_CONTROLS",))
        self.joints = JointBusCodec()
        self.torques = FrameAssembler("torque")
        self.ned = NedConversion(wire.world_frame)
        self.stats = LockstepStats()
        self.can_counts = {"sent": 0, "received": 0, "malformed": 0}
        self._rotor = {}       # tick -> rotor thrusts
        self._torque = {}      # tick mod 65536 -> joint torques
        self.failsafe = None

    # -- sending ---------------------------------------------------------------
    def _tick_messages(self, k: int, truth, meas, pose_new: bool, pose_count: int,
                       joint_new: bool, end: bool = False):
        datagrams = []
        if pose_new:
            ms = round(k * self.dt * 1e3)
            datagrams.append(self.mav.pack(self.mav.attitude(
                ms, self.ned.euler_to_ned(meas.euler_zyx_rad),
                self.ned.body_rate_to_frd(truth.omega_body_rad_s))))
            datagrams.append(self.mav.pack(self.mav.local_position(
                ms, self.ned.position_to_ned(meas.p_world_m),
                self.ned.position_to_ned(truth.v_world_m_s))))
        if not end and k % round(self.cfg.conditions.control_rate_hz) == 0:
            datagrams.append(self.mav.pack(self.mav.heartbeat(vehicle=True)))
        frames = self.joints.encode_state(JointState(k, meas.q_joint_rad, pose_count,
                                                     joint_new, end))
        return datagrams, frames

    def _send(self, datagrams, frames) -> None:
        for d in datagrams:
            self.udp.send(d)
        for f in frames:
            self.bus.send(f)
            self.can_counts["sent"] += 1

    # -- receiving -------------------------------------------------------------
    def _drain(self) -> None:
        for data, _addr in self.udp.recv_all():
            for m in self.mav.parse(data):
                tick, rem = divmod(m.time_usec, self.dt_us)
                if rem == 0:
                    self._rotor[tick] = self.mav.rotor_thrust_from(m, self.wire.thrust_full_scale_n)
        for done in drain_bus(self.bus, self.joints, self.torques, self.can_counts):
            self._torque[done.tick] = done.joint_torque_nm

    def _reply(self, k: int):
        tick16 = k % TICK_MODULO
        if k in self._rotor and tick16 in self._torque:
            return Commands(self._rotor.pop(k), self._torque.pop(tick16))
        return None

    def _wait_reply(self, k: int, resend) -> Commands | None:
        w = self.wire
        t_sent = time.perf_counter()
        deadline = t_sent + w.lockstep_timeout_s
        resends = 0
        fds = [self.udp, self.bus]
        while True:
            self._drain()
            reply = self._reply(k)
            if reply is not None:
                self.stats.latency_s.append(time.perf_counter() - t_sent)
                return reply
            now = time.perf_counter()
            if now >= deadline:
                if resends >= w.lockstep_max_resends:
                    return None
                resends += 1
                self.stats.resends += 1
                if resends == 1:
                    self.stats.stalls += 1
                resend()
                deadline = now + w.lockstep_timeout_s
            select.select(fds, [], [], max(0.0, deadline - now))

    # -- the run ---------------------------------------------------------------
    def run_lockstep(self, on_tick=None, trace_path=None) -> dict:
        cfg = self.cfg
        n_ticks = round(cfg.scenario.duration_s / self.dt)
        held = None
        held_since = 0.0
        pose_count = 0
        self._await_controller()
        wall0 = time.perf_counter()
        sim_time = 0.0
        for k in range(n_ticks):
            t = k * self.dt
            truth = self.plant.truth()
            meas, pose_new, joint_new = self.sensors.sample(k, truth)
            pose_count += int(pose_new)
            datagrams, frames = self._tick_messages(k, truth, meas, pose_new, pose_count,
                                                    joint_new)
            self._send(datagrams, frames)
            reply = self._wait_reply(k, lambda: self._send(datagrams, frames))
            self.stats.ticks += 1
            if reply is None:
                self.stats.missed += 1
                if held is None or t - held_since > self.wire.stale_after_s:
                    self.failsafe = {"engaged_at_s": t, "reason": "controller commands stale"}
                    self.metrics.diverged_at_s = t
                    self.metrics.divergence_reason = "failsafe: controller commands stale"
                    sim_time = t
                    break
                cmd = held
            else:
                cmd, held, held_since = reply, reply, t
            x_e_d, _ = self.desired(t)
            if not self.metrics.record(truth, x_e_d, None, cmd):
                sim_time = t
                break
            self.plant.step(cmd.rotor_thrust_n, cmd.joint_torque_nm, self.dt)
            sim_time = t + self.dt
            if on_tick:
                on_tick(k, n_ticks)
        wall = time.perf_counter() - wall0
        self._end_of_run(n_ticks)
        if trace_path:
            self.metrics.save_trace(trace_path)
        summary = self.metrics.summary(sim_time, wall, cfg.to_dict())
        summary["wire"] = self.wire_report()
        summary["failsafe"] = self.failsafe
        return summary

    def _await_controller(self, timeout_s: float = 10.0) -> None:
        """Start tick 0 once the controller's HEARTBEAT is heard (or after timeout_s)."""
        end = time.perf_counter() + timeout_s
        while self.mav.counters.heartbeat == 0 and time.perf_counter() < end:
            select.select([self.udp], [], [], 0.1)
            self._drain()

    def _end_of_run(self, k: int) -> None:
        truth = self.plant.truth()
        meas, _, _ = self.sensors.sample(k, truth)
        _, frames = self._tick_messages(k, truth, meas, False, 0, False, end=True)
        self._send([], frames)
        for _ in range(2):         # repeats in case one is lost; not counted as sent
            for f in frames:
                self.bus.send(f)

    def wire_report(self) -> dict:
        """Per stream: what this side sent, and what it received of the peer's stream."""
        rx = self.mav.counters.as_dict()
        sent = rx.pop("sent")
        return {"mavlink_sim_to_controller": {"sent": sent},
                "mavlink_controller_to_sim": rx,
                "can_joint_state": {"sent": self.can_counts["sent"]},
                "can_joint_torque": {"received": self.can_counts["received"],
                                     "malformed": self.can_counts["malformed"]},
                "lockstep": self.stats.as_dict()}

    def close(self) -> None:
        self.udp.close()
        self.bus.shutdown()

