"""Flight recorder: every run to MCAP (docs/log-format.md).

log_time is sim time (so lockstep logs repeat exactly), publish_time is wall time. Our own
channels are JSON with a JSON Schema; the vehicle and the EE poses also go out in
Foxglove's well-known schemas (Protobuf), so Foxglove shows the vehicle and the arm moving.
The file is written in small chunks straight to disk: after a SIGKILL it is readable up to
its last complete chunk; `finish()` (also on SIGINT / SIGTERM) writes the summary section.
The recorder only writes; `quadarm_sitl.flightlog.reader` only reads.
"""

from __future__ import annotations

import json
import subprocess
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import orjson
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set
import pinocchio as pin

from quadarm_iface.frames import rotation_from_zyx
from quadarm_iface.types import Commands
from quadarm_sim.plant import PlantTruth
from quadarm_sim.world import WorldState
from quadarm_sim.world_spec import GRASP_OUTCOMES

from quadarm_sitl.code_version import code_version
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.live import ChannelSpec

CHUNK_SIZE = 64 * 1024        # ~0.2 s of flight: what a SIGKILL may lose at most
TF_EVERY = 5                  # FrameTransforms and poses every 5th tick (50 Hz at 250 Hz)
PACKAGES = ("quadarm-sitl", "pin", "numpy", "pymavlink", "python-can", "cantools", "mcap",
            "foxglove-sdk")

def _vec(n: int) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n}


def _object(props: dict) -> dict:
    return {"type": "object", "properties": props, "required": list(props),
            "additionalProperties": False}


MAVLINK_SCHEMA = {   # `fields` holds whatever the message has: not closed
    "type": "object", "required": ["t_s", "msgid", "name", "seq", "sysid", "compid",
                                   "raw_hex", "fields"],
    "properties": {"t_s": {"type": "number"}, "msgid": {"type": "integer"},
                   "name": {"type": "string"}, "seq": {"type": "integer"},
                   "sysid": {"type": "integer"}, "compid": {"type": "integer"},
                   "raw_hex": {"type": "string"}, "fields": {"type": "object"}}}

JSON_CHANNELS = {
    T.TRUTH: ("quadarm.PlantTruth", _object({
        "t_s": {"type": "number"}, "p_world_m": _vec(3), "euler_zyx_rad": _vec(3),
        "v_world_m_s": _vec(3), "omega_body_rad_s": _vec(3), "q_joint_rad": _vec(5),
        "qd_joint_rad_s": _vec(5), "ee_p_world_m": _vec(3), "ee_R_world": _vec(9),
        "ee_euler_zyx_rad": _vec(3), "rotor_thrust_n": _vec(4)})),
    T.DESIRED_EE: ("quadarm.DesiredEE", _object({
        "t_s": {"type": "number"}, "x_e_d": _vec(6), "x_e_d_dot": _vec(6)})),
    T.COMMANDS: ("quadarm.Commands", _object({
        "t_s": {"type": "number"}, "rotor_thrust_n": _vec(4), "joint_torque_nm": _vec(5),
        "source": {"type": "string", "enum": ["controller", "held", "failsafe"]}})),
    # the paper controller's layout, typed; any other controller's names: floats or lists
    # of floats (null: a value that was not a number, NaN)
    T.INTERNALS: ("quadarm.ControllerInternals", {
        "type": "object", "required": ["t_s"],
        "properties": {
            "t_s": {"type": "number"}, "x_e_d": _vec(6), "zeta_r": _vec(9),
            "zeta_r_dot": _vec(9), "clik_error": _vec(6), "f_z_n": {"type": "number"},
            "theta_r_rad": {"type": "number"}, "phi_r_rad": {"type": "number"},
            "alpha": _vec(11), "M_norm": {"type": "number"}, "M0_norm": {"type": "number"},
            "sigma_b_clik": _vec(2)},
        "additionalProperties": {"oneOf": [
            {"type": ["number", "null"]},
            {"type": "array", "items": {"type": ["number", "null"]}}]}}),
    T.EE_ERROR: ("quadarm.EeError", _object({
        "t_s": {"type": "number"}, "position_m": {"type": "number"},
        "orientation_rad": {"type": "number"}})),
    T.WORLD: ("quadarm.WorldState", _object({
        "t_s": {"type": "number"}, "wind_world_m_s": _vec(3), "drag_body": _vec(6),
        "contact_force_world_n": _vec(3), "penetration_m": {"type": "number"},
        "ee_v_world_m_s": _vec(3), "push_vehicle_world": _vec(6), "push_ee_world": _vec(6),
        "payload_held": {"type": "boolean"}, "payload_mass_kg": {"type": "number"},
        "payload_grasp": {"type": "string", "enum": list(GRASP_OUTCOMES)},
        "payload_grasp_distance_m": {"type": "number"}})),
    T.MAVLINK_SIM_TO_CONTROLLER: ("quadarm.MavlinkMessage", MAVLINK_SCHEMA),
    T.MAVLINK_CONTROLLER_TO_SIM: ("quadarm.MavlinkMessage", MAVLINK_SCHEMA),
    T.CAN_JOINT_BUS: ("quadarm.CanFrame", _object({
        "t_s": {"type": "number"}, "arbitration_id": {"type": "integer"},
        "is_extended_id": {"type": "boolean"}, "dlc": {"type": "integer"},
        "data_hex": {"type": "string"}, "name": {"type": ["string", "null"]},
        "signals": {"type": ["object", "null"]}})),
    T.WIRE_EVENTS: ("quadarm.WireEvent", _object({
        "t_s": {"type": "number"}, "event": {"type": "string"},
        "detail": {"type": "object"}})),
    T.FLIGHT_STATUS: ("quadarm.FlightStatus", _object({
        "t_s": {"type": "number"}, "wall_s": {"type": "number"}, "rtf": {"type": "number"},
        "rotor_limit_min_n": {"type": ["number", "null"]},
        "rotor_limit_max_n": {"type": ["number", "null"]},
        "command_source": {"type": "string", "enum": ["controller", "held", "failsafe"]},
        "failsafe": {"type": "boolean"},
        "wire": {"type": ["object", "null"]}})),
}
PROTOBUF_CHANNELS = {T.TF: FrameTransforms, T.EE_DESIRED_POSE: PoseInFrame,
                     T.EE_ACTUAL_POSE: PoseInFrame, T.WORLD_SCENE: SceneUpdate}


def channel_spec(topic: str) -> ChannelSpec:
    """The topic's message encoding and schema, as the MCAP and the live view give them."""
    if topic in JSON_CHANNELS:
        name, schema = JSON_CHANNELS[topic]
        return ChannelSpec("json", name, "jsonschema", json.dumps(schema).encode())
    cls = PROTOBUF_CHANNELS[topic]
    return ChannelSpec("protobuf", cls.DESCRIPTOR.full_name, "protobuf",
                       build_file_descriptor_set(message_class=cls).SerializeToString())
# the 3-D view's arrows: metres per m/s of wind, per newton of force
WIND_ARROW_M_PER_M_S = 0.1
FORCE_ARROW_M_PER_N = 0.05


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def package_versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


class _ChunkFlushingFile:
    """A buffered file that goes to disk after every large write (a chunk), so that a
    killed process leaves every complete chunk readable."""

    def __init__(self, f):
        self._f = f

    def write(self, data) -> int:
        n = self._f.write(data)
        if len(data) >= 4096:
            self._f.flush()
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def _ns(t_s: float) -> int:
    return round(t_s * 1e9)


def _dumps(obj: dict) -> bytes:
    """A record's JSON: orjson (15x faster than json on float-heavy records), except for the
    rare record with a null, where json.dumps writes what orjson cannot: NaN and inf stay
    NaN and inf (orjson would turn them into null)."""
    try:
        data = orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY)
    except orjson.JSONEncodeError:          # e.g. a non-contiguous array
        data = b"null"
    return data if b"null" not in data else json.dumps(obj, default=_l).encode()


def _l(v) -> list:
    return [float(x) for x in np.asarray(v).ravel()]


def _place(pose, position, quaternion: pin.Quaternion) -> None:
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    o = pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in quaternion.coeffs())


class FlightRecorder:
    def __init__(self, path: str | Path | None, config: dict, seed: int, transport: str,
                 mode: str | None = None, live=None):
        """`mode` (lockstep, realtime: wire runs) goes into the `run` metadata. `live`: a
        live sink (quadarm_sitl.flightlog.live) that gets every message as it is written;
        with `path` None there is no file and only what the live view asks for is made."""
        self.path = None if path is None else Path(path)
        self.live = live
        self.writer = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = _ChunkFlushingFile(open(self.path, "wb"))
            self.writer = Writer(self._file, chunk_size=CHUNK_SIZE,
                                 compression=CompressionType.ZSTD)
            self.writer.start(profile="", library="quadarm-sitl")
            self.writer.add_metadata("run", {
                "seed": str(seed), "transport": transport, "git_revision": git_revision(),
                "config": json.dumps(config, default=str),
                "packages": json.dumps(package_versions()),
                "code": json.dumps(code_version()),
                "started_wall_ns": str(time.time_ns()),
                **({"mode": mode} if mode else {})})
        self._channels = {}
        for topic in (*JSON_CHANNELS, *PROTOBUF_CHANNELS):
            if topic not in T.WORLD_TOPICS:        # those when the world first speaks
                self._register(topic)
        self.finished = False

    def _register(self, topic: str) -> None:
        spec = channel_spec(topic)
        if self.writer is not None:
            sid = self.writer.register_schema(spec.schema_name, spec.schema_encoding,
                                              spec.schema_data)
            self._channels[topic] = self.writer.register_channel(
                topic, spec.message_encoding, sid)
        else:
            self._channels[topic] = None
        if self.live is not None:
            self.live.advertise(topic, spec)

    def _wanted(self, topic: str) -> bool:
        """Whether a message of `topic` goes anywhere: the file takes every one."""
        return self.writer is not None or self.live.wants(topic)

    def _write(self, topic: str, t_s: float, data: bytes) -> None:
        if self.writer is not None:
            self.writer.add_message(self._channels[topic], log_time=_ns(t_s), data=data,
                                    publish_time=time.time_ns())
        if self.live is not None:
            self.live.publish(topic, _ns(t_s), data)

    def _json(self, topic: str, t_s: float, obj: dict) -> None:
        if self._wanted(topic):
            self._write(topic, t_s, _dumps({"t_s": t_s, **obj}))

    # -- the plant's side -------------------------------------------------------
    def truth(self, tick: int, t: float, truth: PlantTruth, frame_tree, x_e_d,
              x_e_d_dot) -> None:
        """One tick of ground truth at log time t = tick * dt (its own `t_s` is the plant's
        clock, which the metrics use). `frame_tree()` gives the bodies' placements (asked
        for on the ticks that log them)."""
        if self._wanted(T.TRUTH):
            self._write(T.TRUTH, t, _dumps({
                "t_s": truth.t_s,
                "p_world_m": truth.p_world_m, "euler_zyx_rad": truth.euler_zyx_rad,
                "v_world_m_s": truth.v_world_m_s, "omega_body_rad_s": truth.omega_body_rad_s,
                "q_joint_rad": truth.q_joint_rad, "qd_joint_rad_s": truth.qd_joint_rad_s,
                "ee_p_world_m": truth.ee_p_world_m, "ee_R_world": truth.ee_R_world.ravel(),
                "ee_euler_zyx_rad": truth.ee_euler_zyx_rad,
                "rotor_thrust_n": truth.rotor_thrust_n}))
        self._json(T.DESIRED_EE, t, {"x_e_d": x_e_d, "x_e_d_dot": x_e_d_dot})
        if tick % TF_EVERY == 0:
            self._foxglove(t, truth, frame_tree, x_e_d)

    def ee_error(self, t_s: float, position_m: float, orientation_rad: float) -> None:
        """The EE errors the metrics measured at t_s (FlightMetrics.record)."""
        self._json(T.EE_ERROR, t_s, {"position_m": position_m,
                                     "orientation_rad": orientation_rad})

    def status(self, t_s: float, status: dict) -> None:
        """Once a second: the flight's pace, the command source, the wire's health."""
        self._json(T.FLIGHT_STATUS, t_s, status)

    def _foxglove(self, t: float, truth: PlantTruth, frame_tree, x_e_d) -> None:
        sec, nsec = divmod(_ns(t), 1_000_000_000)
        if self._wanted(T.TF):
            self._transforms(t, sec, nsec, frame_tree())
        for topic, p, R in ((T.EE_DESIRED_POSE, x_e_d[:3], rotation_from_zyx(x_e_d[3:])),
                            (T.EE_ACTUAL_POSE, truth.ee_p_world_m, truth.ee_R_world)):
            if not self._wanted(topic):
                continue
            pose = PoseInFrame()
            pose.timestamp.seconds, pose.timestamp.nanos = sec, nsec
            pose.frame_id = "world"
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in p)
            qx, qy, qz, qw = (float(v) for v in pin.Quaternion(R).coeffs())
            o = pose.pose.orientation
            o.x, o.y, o.z, o.w = qx, qy, qz, qw
            self._write(topic, t, pose.SerializeToString())

    def _transforms(self, t: float, sec: int, nsec: int, frame_tree) -> None:
        tf = FrameTransforms()
        for parent, child, p, q in frame_tree:
            x = tf.transforms.add()
            x.timestamp.seconds, x.timestamp.nanos = sec, nsec
            x.parent_frame_id, x.child_frame_id = parent, child
            x.translation.x, x.translation.y, x.translation.z = (float(v) for v in p)
            x.rotation.x, x.rotation.y, x.rotation.z, x.rotation.w = (float(v) for v in q)
        self._write(T.TF, t, tf.SerializeToString())

    def world(self, tick: int, t: float, state: WorldState, surface,
              truth: PlantTruth) -> None:
        """What the world does at tick (scenarios with a world): every tick as JSON, and
        every TF_EVERY-th tick as a Foxglove scene (the wind at the vehicle, the contact
        force and the pushes as arrows, the surface as a thin box)."""
        if T.WORLD not in self._channels:
            for topic in T.WORLD_TOPICS:
                self._register(topic)
        if self._wanted(T.WORLD):
            self._write(T.WORLD, t, _dumps(state._asdict()))    # its t_s: the plant's clock
        if tick % TF_EVERY == 0 and self._wanted(T.WORLD_SCENE):
            self._world_scene(t, state, surface, truth.p_world_m, truth.ee_p_world_m)

    def _world_scene(self, t: float, state: WorldState, surface, vehicle_p, ee_p) -> None:
        sec, nsec = divmod(_ns(t), 1_000_000_000)
        update = SceneUpdate()
        entity = update.entities.add()
        entity.timestamp.seconds, entity.timestamp.nanos = sec, nsec
        entity.frame_id, entity.id = "world", "world"
        arrows = ((vehicle_p, state.wind_world_m_s * WIND_ARROW_M_PER_M_S,
                   (0.2, 0.6, 1.0)),
                  (ee_p, state.contact_force_world_n * FORCE_ARROW_M_PER_N,
                   (1.0, 0.3, 0.2)),
                  (ee_p, state.push_ee_world[:3] * FORCE_ARROW_M_PER_N,
                   (1.0, 0.8, 0.1)),
                  (vehicle_p, state.push_vehicle_world[:3] * FORCE_ARROW_M_PER_N,
                   (1.0, 0.8, 0.1)))
        for at, vector, rgb in arrows:
            length = float(np.linalg.norm(vector))
            if length < 1e-6:
                continue
            a = entity.arrows.add()
            _place(a.pose, at, pin.Quaternion.FromTwoVectors(np.array([1.0, 0.0, 0.0]),
                                                            vector / length))
            a.shaft_length, a.shaft_diameter = 0.8 * length, 0.01
            a.head_length, a.head_diameter = 0.2 * length, 0.025
            a.color.r, a.color.g, a.color.b, a.color.a = (*rgb, 1.0)
        if surface is not None:
            c = entity.cubes.add()
            n = np.asarray(surface.normal_world)
            _place(c.pose, np.asarray(surface.point_world_m) - 0.005 * n,
                   pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), n))
            c.size.x, c.size.y, c.size.z = 1.0, 1.0, 0.01
            c.color.r, c.color.g, c.color.b, c.color.a = 0.6, 0.6, 0.6, 0.5
        self._write(T.WORLD_SCENE, t, update.SerializeToString())

    def commands(self, t_s: float, cmd: Commands, source: str) -> None:
        self._json(T.COMMANDS, t_s, {"rotor_thrust_n": cmd.rotor_thrust_n,
                                              "joint_torque_nm": cmd.joint_torque_nm,
                                              "source": source})

    # -- the controller's side ---------------------------------------------------
    def internals(self, t_s: float, values: dict) -> None:
        self._json(T.INTERNALS, t_s, values)

    # -- the wire -------------------------------------------------------------------
    def mavlink(self, t_s: float, topic: str, msg) -> None:
        if not self._wanted(topic):
            return
        fields = {k: (v if not isinstance(v, (bytes, bytearray)) else v.hex())
                  for k, v in msg.to_dict().items() if k != "mavpackettype"}
        self._json(topic, t_s, {
            "msgid": msg.get_msgId(), "name": msg.get_type(), "seq": msg.get_seq(),
            "sysid": msg.get_srcSystem(), "compid": msg.get_srcComponent(),
            "raw_hex": bytes(msg.get_msgbuf()).hex(), "fields": fields})

    def can_frame(self, t_s: float, frame, decoded) -> None:
        if not self._wanted(T.CAN_JOINT_BUS):
            return
        self._json(T.CAN_JOINT_BUS, t_s, {
            "arbitration_id": frame.arbitration_id, "is_extended_id": frame.is_extended_id,
            "dlc": frame.dlc, "data_hex": bytes(frame.data).hex(),
            "name": decoded[0] if decoded else None,
            "signals": ({k: float(v) for k, v in decoded[2].items()} if decoded else None)})

    def event(self, t_s: float, event: str, **detail) -> None:
        self._json(T.WIRE_EVENTS, t_s, {"event": event, "detail": detail})

    def fault(self, t_s: float, stream: str, kind: str) -> None:
        """An injected fault (quadarm_sitl.wire.faults, the sensors'), at the tick flown."""
        self.event(t_s, "fault", stream=stream, kind=kind)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        """However the run ends (an exception included), the file is finished: readable
        by an indexed reader; with no `summary` metadata unless finish(summary) came first."""
        self.finish()

    def finish(self, summary: dict | None = None) -> None:
        """Write the `summary` metadata (the run's final summary, as its --summary file
        has it; none when the run ended without one) and the summary section."""
        if self.finished:
            return
        self.finished = True
        if self.writer is None:
            return
        if summary is not None:
            from quadarm_sitl.flight.summary import clean
            self.writer.add_metadata("summary", {"json": json.dumps(clean(summary))})
        self.writer.finish()
        self._file.close()

