"""The simulator process: the vehicle's side of the wire (`quadarm-sitl sim`).

`Simulator` is the endpoint (firmware_iface/SPEC.md): at tick k it emits the tick's sensor
data (MAVLink pose on pose ticks, JointState A/B/C every tick) and collects the
controller's answers (HIL_ACTUATOR_CONTROLS, JointTorque A/B/C, the telemetry), checking
what it receives into its `answers` (quadarm_sitl.wire.answers). `quadarm-sitl sim` flies
the tick loop (quadarm_sitl.flight.loop) over the lockstep or real-time link
(quadarm_sitl.wire.sim_links), which decide when to send, how long to wait and which
answer counts, through `receive()` and `answers` only. `GroundStation` is its MAVLink
output to a ground station (each message once, re-sends never) and the answers to what a
ground station, or the controller, asks: the read-only parameters and AUTOPILOT_VERSION
(docs/ground-station.md).
"""

from __future__ import annotations

import math
import select
import time

import numpy as np

from quadarm_iface.joint_bus import FrameAssembler, JointState, drain_bus
from quadarm_iface.ned import NedConversion
from quadarm_iface.parameters import parameter_values
from quadarm_iface.status_text import FAILURE_SEVERITY, StatusTextAssembler
from quadarm_iface.telemetry import (NAMED_ARRAY_ID, Internals, internals_from, named_from,
                                     parse_layout)

from quadarm_sitl.config import RunConfig
from quadarm_sitl.config.wire import WireConfig
from quadarm_sitl.flight.controllers import ControllerFailure, invalid_commands
from quadarm_sitl.flightlog import topics
from quadarm_sitl.flightlog.recorder import FlightRecorder
from quadarm_sitl.wire.answers import AnswerStore
from quadarm_sitl.wire.endpoint import SIM_TO_CONTROLLER, Endpoint
from quadarm_sitl.wire.ground_station import REQUESTS, GroundStation, answers
from quadarm_sitl.wire.links import GroundStationLink

class Simulator(Endpoint):
    def __init__(self, cfg: RunConfig, wire: WireConfig, can_interface: str,
                 recorder: FlightRecorder | None = None, gcs_fd: int | None = None):
        """`gcs_fd`: the ground station's datagram socket (`run --gcs` in a namespace); else
        UDP to `gcs_port` when set; else no ground station."""
        super().__init__(cfg, wire, can_interface, SIM_TO_CONTROLLER,
                         ("HIL_ACTUATOR_CONTROLS", "DEBUG_FLOAT_ARRAY", "STATUSTEXT",
                          *REQUESTS))
        ids = wire.ids
        self.own_ids = (ids.sim_system, ids.sim_component)
        self.parameters = parameter_values(
            cfg.conditions.control_rate_hz, cfg.conditions.pose_rate_hz,
            cfg.conditions.joint_rate_hz, self.dt_us, round(cfg.scenario.duration_s / self.dt),
            ids, wire.thrust_full_scale_n, wire.telemetry)
        self.gcs = None
        if gcs_fd is not None or wire.gcs_port:
            link = (GroundStationLink(fd=gcs_fd) if gcs_fd is not None
                    else GroundStationLink(wire.host, wire.gcs_port))
            self.gcs = GroundStation(link, self.own_ids, self.parameters, wire.signing_key)
        self.requests_answered = 0     # PARAM_VALUE etc. sent to the controller
        self.recorder = recorder
        if recorder:                   # the log's view of the bus: every frame, in order
            self.frames_heard = []
        self.tick = -1                 # the tick being flown (log time of what has no stamp)
        self.tick_begun = -1           # the last tick the loop began (log time of faults)
        self.torques = FrameAssembler("torque")
        self.ned = NedConversion(wire.world_frame)
        self.answers = AnswerStore(wire.telemetry)   # the controller's, by tick
        self.arrivals = {"actuator_controls": [], "joint_torque": []}   # wall times
        self.input_checks = {"nonfinite_setpoints": 0, "setpoints_out_of_range": 0}
        self._mavlink_to_log = []      # (t_s, topic, message): logged off the critical path
        self.stop_requested = None     # set (to a signal name) by a signal handler
        self.status_texts = StatusTextAssembler()
        self._last_text = ""           # the last complete STATUSTEXT below the failure's severity
        self.controller_failure: ControllerFailure | None = None   # as it told us (SPEC.md)
        self.internals_layout = None   # a controller's own internals' layout, as announced

    def begin_tick(self, k: int) -> None:
        self.tick = self.tick_begun = k

    def _note_fault(self, stream: str, kind: str) -> None:
        """An injected fault is an event of the flight log, at the tick being flown."""
        if self.recorder and self.tick_begun >= 0:
            self.recorder.fault(self.tick_begun * self.dt, stream, kind)

    # -- sending ---------------------------------------------------------------
    def resend(self, k: int, sent: tuple[list, list]) -> None:
        """Tick k's datagrams and frames once more (lockstep: its answer is late)."""
        self.transmit(*sent)
        if self.recorder:
            self.recorder.event(k * self.dt, "resend", tick=k)

    def tick_messages(self, k: int, truth, meas, pose_new: bool, pose_count: int,
                      joint_new: bool, end: bool = False):
        """The datagrams and frames of tick k (SPEC.md, lockstep step 1)."""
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
        if self.gcs is not None:
            self.gcs.copy(messages)        # sent once by flush_gcs, never with a re-send
        datagrams = [self.mav.pack(m) for m in messages]
        if self.recorder:
            self._mavlink_to_log += [(k * self.dt, topics.MAVLINK_SIM_TO_CONTROLLER, m) for m in messages]
        frames = self.joints.encode_state(JointState(k, meas.q_joint_rad, pose_count,
                                                     joint_new, end))
        return datagrams, frames

    def flush_gcs(self) -> None:
        """The ground station's copy of the tick's messages (after the controller's)."""
        if self.gcs is not None:
            self.gcs.flush()

    # -- receiving -------------------------------------------------------------
    def receive(self) -> None:
        """Everything that has arrived: the controller's answers into `answers` (checked
        and counted), its requests answered, the ground station served."""
        if self.gcs is not None:
            self.gcs.serve()
        for data, _addr in self.udp.recv_all():
            for m in self.mav.parse(data):
                kind = m.get_type()
                if kind in REQUESTS:       # the controller asks: answered to it at once
                    for reply in answers(m, self.own_ids, self.parameters):
                        self.udp.send(self.mav.pack(reply))
                        self.requests_answered += 1
                    continue
                if kind == "STATUSTEXT":
                    self._on_status_text(m)
                    continue
                tick, rem = (divmod(m.time_usec, self.dt_us) if kind != "HEARTBEAT"
                             else (self.tick, 0))
                if self.recorder and self.tick >= 0:
                    self._mavlink_to_log.append((tick * self.dt, topics.MAVLINK_CONTROLLER_TO_SIM, m))
                if rem != 0:
                    continue
                if kind == "HIL_ACTUATOR_CONTROLS":
                    self.arrivals["actuator_controls"].append(time.perf_counter())
                    self.answers.put_rotors(tick, self._checked_setpoints(m.controls[:4]))
                elif kind == "DEBUG_FLOAT_ARRAY" and m.name == "CTRL":
                    self.answers.put_internals(tick, self._internals_of(m))
        for done in drain_bus(self.bus, self.joints, self.torques, self.can_counts,
                              self._torque_in_window, self.frames_heard):
            self.arrivals["joint_torque"].append(time.perf_counter())
            self.answers.put_torques(self.window.flown(done.tick, self.tick),
                                    done.joint_torque_nm)

    def _internals_of(self, m) -> Internals | None:
        """The internals a telemetry message carries: the paper's layout, none, or a
        controller's own names by the layout it announced (None before it did)."""
        if m.array_id != NAMED_ARRAY_ID:
            return internals_from(m)
        return named_from(m, self.internals_layout) if self.internals_layout else None

    def _on_status_text(self, m) -> None:
        """A STATUSTEXT of the controller (logged at the tick flown): a complete one of
        severity CRITICAL or worse is its failure (SPEC.md, "When the controller fails"),
        with the text before it (its traceback) when there was one."""
        if self.recorder and self.tick >= 0:
            self._mavlink_to_log.append((self.tick * self.dt, topics.MAVLINK_CONTROLLER_TO_SIM, m))
        done = self.status_texts.add(m)
        if done is None:
            return
        severity, text = done
        if (layout := parse_layout(text)) is not None:
            self.internals_layout = layout
        elif severity > FAILURE_SEVERITY:
            self._last_text = text
        elif self.controller_failure is None:
            reason = text if text.startswith("the controller") else f"the controller failed: {text}"
            self.controller_failure = ControllerFailure(reason, self._last_text)

    def _torque_in_window(self, tick16: int) -> bool:
        """A JointTorque frame answers a tick flown (late answers to re-sends included)."""
        return self.window.flown(tick16, self.tick) is not None

    def _checked_setpoints(self, controls) -> np.ndarray:
        """Rotor setpoints from HIL_ACTUATOR_CONTROLS, in N: outside the encoding's [-1, 1]
        counted (`setpoints_out_of_range`; the vehicle's limits, which the full scale
        carries, saturate them in the failsafe as in process); NaN or inf counted and the
        controller's failure, as a step's non-finite thrust is in process (SPEC.md, "When
        the controller fails"): the links hand the failure over before any answer, so
        these setpoints never fly."""
        c = [float(v) for v in controls]
        if not all(math.isfinite(v) for v in c):
            self.input_checks["nonfinite_setpoints"] += 1
            if self.controller_failure is None:
                i = next(i for i, v in enumerate(c) if not math.isfinite(v))
                self.controller_failure = invalid_commands(
                    f"rotor_thrust_n[{i}] is {c[i]}",
                    f"HIL_ACTUATOR_CONTROLS.controls[{i}] = {c[i]} (time_usec of tick "
                    f"{self.tick})")
            return np.full(4, np.nan)
        if any(abs(v) > 1.0 for v in c):
            self.input_checks["setpoints_out_of_range"] += 1
        return np.array(c) * self.wire.thrust_full_scale_n

    def await_controller(self) -> None:
        """Start tick 0 once the controller's HEARTBEAT is heard (or after
        `discovery_timeout_s`, 120 s); the accounts then start afresh (the discovery is not
        part of the run)."""
        end = time.perf_counter() + self.wire.discovery_timeout_s
        while self.mav.counters.heartbeat == 0 and time.perf_counter() < end:
            select.select([self.udp], [], [], 0.1)
            self.receive()
        self.mav.counters.heartbeat = 0
        self.start_cpu_clock()

    # -- the flight log ------------------------------------------------------------
    def log_traffic(self, recorder) -> None:
        """The wire's MAVLink messages and joint-bus frames since the last call."""
        for record in self._mavlink_to_log:
            recorder.mavlink(*record)
        self._mavlink_to_log.clear()
        if self.frames_heard:
            self._log_frames(recorder)

    def _log_frames(self, recorder) -> None:
        """Every frame on the bus since the last call (the node's own, heard back or kept
        when sent, and everything it read), decoded here, off the tick's path: a frame of
        ours for a recent tick at that tick's sim time, anything else (EndOfRun, foreign,
        out of the window) at the sim time of the tick being flown."""
        n = len(self.frames_heard)        # (a delay line's thread may append meanwhile)
        frames = self.frames_heard[:n]
        del self.frames_heard[:n]
        for frame in frames:
            decoded = self.joints.decode(frame)
            k = self.tick
            if decoded is not None and not decoded[2].get("EndOfRun"):
                k = self.window.flown(decoded[1], self.tick)
                k = self.tick if k is None else k
            recorder.can_frame(max(k, 0) * self.dt, frame, decoded)

    # -- the end ---------------------------------------------------------------
    def end_of_run(self, end_tick: int, truth, meas) -> None:
        """EndOfRun (three times) with the tick after the last one flown, then read what
        is still on its way for 50 ms (an answer to a re-send, the last frames): counted
        as received, not as lost, and logged."""
        self.tick = end_tick
        _, frames = self.tick_messages(end_tick, truth, meas, False, 0, False, end=True)
        for _ in range(3):             # three times, in case one is lost
            self.transmit([], frames)
        end = time.perf_counter() + 0.05
        while time.perf_counter() < end:
            self.receive()
            if self.recorder:
                self.log_traffic(self.recorder)
            time.sleep(0.005)

    def accounts(self) -> dict:
        out = super().accounts()      # (its input_checks: the link's report, one account)
        if self.requests_answered:
            out["requests_answered"] = self.requests_answered
        if self.gcs is not None:
            out["ground_station"] = self.gcs.accounts()
        return out

    def close(self) -> None:
        super().close()
        if self.gcs is not None:
            self.gcs.close()
