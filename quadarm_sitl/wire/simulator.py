"""The simulator process: the vehicle's side of the wire (`quadarm-sitl sim`).

`Simulator` is the endpoint (firmware_iface/SPEC.md): at tick k it emits the tick's sensor
data (MAVLink pose on pose ticks, JointState A/B/C every tick) and collects the
controller's answers (HIL_ACTUATOR_CONTROLS, JointTorque A/B/C, the telemetry), checking
what it receives. `run()` flies the tick loop (quadarm_sitl.flight.loop) over the
lockstep or real-time link (quadarm_sitl.wire.sim_links), which decide when to send, how
long to wait and which answer counts. `GroundStation` is its MAVLink output to a ground
station (each message once, re-sends never) and the answers to what a ground station, or
the controller, asks: the read-only parameters and AUTOPILOT_VERSION (docs/ground-station.md).
"""

from __future__ import annotations

import select
import struct
import time

import numpy as np

from quadarm_iface.joint_bus import (FrameAssembler, JointState, TICK_MODULO, drain_bus,
                                     new_bus_counts, read_frames, ticks_ahead)
from quadarm_iface.mavlink_wire import (PARAMETERS, NedConversion, autopilot_version_message,
                                        internals_from, make_mav, param_index,
                                        param_value_message, parameter_values)
from pymavlink.dialects.v20 import common as mavlink2

from quadarm_sitl.config import RunConfig
from quadarm_sitl.config.wire import WireConfig
from quadarm_sitl.flight.loop import TickLoop
from quadarm_sitl.flightlog import topics
from quadarm_sitl.flightlog.recorder import FlightRecorder
from quadarm_sitl.wire.endpoint import SIM_TO_CONTROLLER, Endpoint
from quadarm_sitl.wire.links import GroundStationLink, open_joint_bus

# what the simulator answers (from the ground station, and from the controller)
REQUESTS = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "COMMAND_LONG",
            "FILE_TRANSFER_PROTOCOL")
FTP_NAK, FTP_ERR_UNKNOWN_COMMAND = 129, 7      # MAVLink FTP: no file server here


def _package_version() -> str:
    try:
        from importlib.metadata import version
        return version("quadarm-sitl")
    except Exception:          # noqa: BLE001 - not installed: a source tree
        return "0.0.0"


def answers(msg, own: tuple[int, int], values: tuple[float, ...]) -> list:
    """The messages that answer a request addressed to the vehicle (`own` system /
    component id, or 0 for all): PARAM_VALUE for each parameter on PARAM_REQUEST_LIST, for
    the one named on PARAM_REQUEST_READ and on PARAM_SET (read-only: the value unchanged);
    on COMMAND_LONG MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION) or
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES a COMMAND_ACK (accepted) and AUTOPILOT_VERSION,
    on any other command a COMMAND_ACK (unsupported); a MAVLink FTP request gets a NAK
    (unknown command: there is no file server, so that a ground station that tries FTP for
    the parameters falls back to PARAM_REQUEST_LIST at once). Nothing for anything else."""
    kind = msg.get_type()
    if kind not in REQUESTS or msg.target_system not in (0, own[0]) \
            or msg.target_component not in (0, own[1]):
        return []
    if kind == "FILE_TRANSFER_PROTOCOL":
        return _ftp_nak(msg)
    if kind == "PARAM_REQUEST_LIST":
        return [param_value_message(i, values) for i in range(len(PARAMETERS))]
    if kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
        i = param_index(msg)
        return [] if i is None else [param_value_message(i, values)]
    wants_version = (
        (msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE
         and round(msg.param1) == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        or (msg.command == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
            and round(msg.param1) == 1))
    ack = mavlink2.MAVLink_command_ack_message(
        msg.command, mavlink2.MAV_RESULT_ACCEPTED if wants_version
        else mavlink2.MAV_RESULT_UNSUPPORTED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
    return [ack, autopilot_version_message(_package_version())] if wants_version else [ack]


def _ftp_nak(msg) -> list:
    seq, session, opcode = struct.unpack_from("<HBB", bytes(msg.payload[:4]))
    if opcode >= 128:                    # an ACK or NAK itself: never answered
        return []
    header = struct.pack("<HBBBBBBI", (seq + 1) % 65536, session, FTP_NAK, 1, opcode, 0, 0, 0)
    payload = header + bytes([FTP_ERR_UNKNOWN_COMMAND])
    return [mavlink2.MAVLink_file_transfer_protocol_message(
        0, msg.get_srcSystem(), msg.get_srcComponent(), payload + bytes(251 - len(payload)))]


class GroundStation:
    """The simulator's MAVLink stream to a ground station, on a link of its own
    (GroundStationLink) with its own sequence numbers: a copy of each message of a tick,
    sent once (a lockstep re-send is not copied), and the answers to the ground station's
    requests (`answers`). What it receives never reaches the flight."""

    def __init__(self, link: GroundStationLink, own: tuple[int, int],
                 values: tuple[float, ...], signing_key: bytes | None = None):
        self.link, self.own, self.values = link, own, values
        self.mav = make_mav(*own)
        if signing_key is not None:            # signed as the controller's stream is
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = 3
            self.mav.signing.sign_outgoing = True
        self._rx = make_mav(*own)              # requests: any sender, signed or not
        self._pending: list[bytes] = []
        self.counts = {"copied": 0, "requests": 0, "answered": 0, "ignored": 0,
                       "malformed": 0}

    def fileno(self) -> int:
        return self.link.fileno()

    def _pack(self, msg) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def copy(self, messages) -> None:
        """The GCS copy of a tick's messages, sent by `flush` (packed before the
        controller's copy, so that each message keeps the controller's frame for the log)."""
        self._pending = [self._pack(m) for m in messages]

    def flush(self) -> None:
        for data in self._pending:
            self.link.send(data)
        self.counts["copied"] += len(self._pending)
        self._pending = []

    def serve(self) -> None:
        """Answer what the ground station has sent since the last call."""
        for data in self.link.recv_all():
            try:
                messages = self._rx.parse_buffer(data) or []
            except Exception:                  # noqa: BLE001 - pymavlink raises on some input
                messages = []
                self.counts["malformed"] += 1
            self._rx.buf, self._rx.buf_index = bytearray(), 0
            for m in messages:
                if m.get_type() == "BAD_DATA":
                    self.counts["malformed"] += 1
                    continue
                out = answers(m, self.own, self.values)
                self.counts["requests" if m.get_type() in REQUESTS else "ignored"] += 1
                for reply in out:
                    self.link.send(self._pack(reply))
                self.counts["answered"] += len(out)

    def accounts(self) -> dict:
        return dict(self.counts, sent=self.link.sent, dropped=self.link.dropped,
                    foreign_datagrams=self.link.foreign)

    def close(self) -> None:
        self.link.close()



class Simulator(Endpoint):
    def __init__(self, cfg: RunConfig, wire: WireConfig, can_interface: str,
                 recorder: FlightRecorder | None = None, gcs_fd: int | None = None):
        """`gcs_fd`: the ground station's datagram socket (`run --gcs` in a namespace); else
        UDP to `gcs_port` when set; else no ground station."""
        super().__init__(cfg, wire, can_interface, SIM_TO_CONTROLLER,
                         ("HIL_ACTUATOR_CONTROLS", "DEBUG_FLOAT_ARRAY", *REQUESTS))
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
        # the log's view of the joint bus: a second node on it, as a sniffer would be
        self.sniffer = open_joint_bus(wire, can_interface) if recorder else None
        self.sniffer_counts = new_bus_counts()    # the log's node: only `unreadable` is used
        # answers to ticks up to a second old are late but real (re-sends, delays); frames
        # for older ticks, or for ticks not yet flown, are out of the window and dropped
        self.late_window_ticks = round(cfg.conditions.control_rate_hz)
        self.tick = -1                 # the tick being flown (log time of what has no stamp)
        self.torques = FrameAssembler("torque")
        self.ned = NedConversion(wire.world_frame)
        self._rotor = {}               # tick -> rotor thrusts
        self._torque = {}              # tick mod 65536 -> joint torques
        self._internals = {}           # tick -> the controller's internals (telemetry)
        self.arrivals = {"actuator_controls": [], "joint_torque": []}   # wall times
        self.input_checks = {"nonfinite_setpoints": 0, "saturated_setpoints": 0}
        self._mavlink_to_log = []      # (t_s, topic, message): logged off the critical path
        self.stop_requested = None     # set (to a signal name) by a signal handler

    # -- sending ---------------------------------------------------------------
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
    def _drain(self) -> None:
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
                tick, rem = (divmod(m.time_usec, self.dt_us) if kind != "HEARTBEAT"
                             else (self.tick, 0))
                if self.recorder and self.tick >= 0:
                    self._mavlink_to_log.append((tick * self.dt, topics.MAVLINK_CONTROLLER_TO_SIM, m))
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
        ahead = ticks_ahead(tick16, self.tick % TICK_MODULO)
        if -self.late_window_ticks <= ahead <= 0 and self.tick + ahead >= 0:
            return self.tick + ahead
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

    def await_controller(self) -> None:
        """Start tick 0 once the controller's HEARTBEAT is heard (or after
        `discovery_timeout_s`, 120 s); the accounts then start afresh (the discovery is not
        part of the run)."""
        end = time.perf_counter() + self.wire.discovery_timeout_s
        while self.mav.counters.heartbeat == 0 and time.perf_counter() < end:
            select.select([self.udp], [], [], 0.1)
            self._drain()
        self.mav.counters.heartbeat = 0

    # -- the flight log ------------------------------------------------------------
    def log_traffic(self, recorder) -> None:
        """The wire's MAVLink messages since the last call, and what the sniffer saw."""
        for record in self._mavlink_to_log:
            recorder.mavlink(*record)
        self._mavlink_to_log.clear()
        if self.sniffer is not None:
            self._sniff(recorder)

    def _sniff(self, recorder) -> None:
        """Every frame the sniffer node saw: a frame of ours for a recent tick at that
        tick's sim time, anything else (EndOfRun, foreign, out of the window) at the sim
        time of the tick being flown."""
        for frame in read_frames(self.sniffer, self.sniffer_counts):
            decoded = self.joints.decode(frame)
            k = self.tick
            if decoded is not None and not decoded[2].get("EndOfRun"):
                k = self._tick_flown(decoded[1])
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
            self._drain()
            if self.recorder:
                self.log_traffic(self.recorder)
            time.sleep(0.005)

    def accounts(self) -> dict:
        out = super().accounts() | {"input_checks": dict(self.input_checks)}
        if self.requests_answered:
            out["requests_answered"] = self.requests_answered
        if self.gcs is not None:
            out["ground_station"] = self.gcs.accounts()
        return out

    def close(self) -> None:
        super().close()
        if self.gcs is not None:
            self.gcs.close()
        if self.sniffer is not None:
            self.sniffer.shutdown()

    # -- the run ---------------------------------------------------------------
    def run(self, mode: str = "lockstep", on_tick=None, trace_path=None) -> dict:
        """Fly the scenario; `mode` is "lockstep" or "realtime"."""
        from quadarm_sitl.wire.sim_links import LockstepLink, RealtimeLink
        link = (RealtimeLink if mode == "realtime" else LockstepLink)(self)
        loop = TickLoop(self.cfg, link, self.recorder, lambda: self.stop_requested, on_tick)
        self.on_fault = loop.on_fault
        return loop.run(trace_path)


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
