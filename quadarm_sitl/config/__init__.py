"""Run configuration: the run file, gain profiles, conditions and scenarios, checked on load.

Every file is TOML with the paper's values as defaults (package data under `data/`);
every error names the file (as given, or `builtin:NAME`), the field and the allowed range
(`ConfigError`), e.g. `run.toml: run.wire.sim_port: 70000 out of range [0, 65535]`.
Values given on the command line are checked on their own first: their errors say
`command line:` instead of a file.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from quadarm_sim.tomlcheck import ConfigError, Table, errors_name_source, load_toml
from quadarm_sitl.config.faults import Faults, faults_from_table, merge_tables
from quadarm_sitl.config.wire import WireConfig, wire_from_table
from quadarm_sim.vehicle import DEFAULT_VEHICLE_TOML, N_JOINTS, VehicleParams, load_vehicle

DATA = resources.files("quadarm_sitl") / "data"
BUILTIN = {
    "vehicle": DEFAULT_VEHICLE_TOML,
    "gains": DATA / "gains.toml",
    "conditions": DATA / "conditions.toml",
    "paper_helix": DATA / "scenarios" / "paper_helix.toml",
    "short_hop": DATA / "scenarios" / "short_hop.toml",
    "run": DATA / "run.toml",
}


@dataclass(frozen=True)
class Gains:
    """One gain profile of the paper's controller (gains.toml)."""
    clik_gain: float
    clik_sigma_filter_tau_s: float
    clik_sigma_rate: bool
    reference_accel_tau_s: float
    velocity_filter_tau_s: float
    velocity_filter_per_sample: bool
    position_kp: float
    position_kv: float
    yaw_kp: float
    yaw_kv: float
    pitch_kp: float
    pitch_kv: float
    roll_kp: float
    roll_kv: float
    attitude_feedforward_tau_s: float
    arm_kp: float
    arm_kv: float


@dataclass(frozen=True)
class Conditions:
    control_rate_hz: float
    pose_rate_hz: float
    joint_rate_hz: float
    sensor_noise: bool
    inertia_scale: float
    scale_gravity: bool


@dataclass(frozen=True)
class Trajectory:
    type: str
    time_law: str
    start_s: float
    move_duration_s: float
    radius_m: float = 0.0
    pitch_m_per_turn: float = 0.0
    turns: float = 0.0
    ee_euler_change_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # waypoints: rows [t_s, dx, dy, dz, dyaw, dpitch, droll] relative to the EE start pose
    waypoints: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    p0_world_m: tuple[float, float, float]
    euler0_zyx_rad: tuple[float, float, float]
    q0_joint_rad: tuple[float, ...]
    trajectory: Trajectory


@dataclass(frozen=True)
class Divergence:
    ee_pos_err_m: float
    ee_rot_err_rad: float
    tilt_rad: float
    speed_m_s: float


@dataclass(frozen=True)
class RunConfig:
    vehicle: VehicleParams
    scenario: Scenario
    gains_name: str
    gains: Gains
    conditions_name: str
    conditions: Conditions
    seed: int
    plant_rate_hz: float
    divergence: Divergence
    wire: WireConfig
    faults: Faults
    sources: dict[str, str]

    def ticks_per(self, rate_hz: float) -> int:
        return round(self.conditions.control_rate_hz / rate_hz)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration, JSON-ready (the summary's `config`)."""
        d = asdict(self)
        d["faults"] = self.faults.to_dict()
        if self.wire.signing_key is not None:
            d["wire"]["signing_key"] = "set (not shown)"
        d["model_decisions"] = MODEL_DECISIONS
        return d


MODEL_DECISIONS = {
    "arm_mount": "arm base (DH frame 0) 0.1 m below the vehicle CoM, z_0 down, x_0 forward",
    "link_mass_distribution": "CoG at the middle of each DH segment, isotropic inertia",
    "ee_frame": "DH frame 5",
    "sensor_hold": "25 Hz pose and 250 Hz joints held between samples (zero-order hold)",
    "noise": "biased Gaussian per sample: value + mean + std * N(0, 1)",
    "inertia_scaling": "M and C scaled by inertia_scale, gravity exact unless scale_gravity",
    "task": "helix 2.5 turns, pitch pi/2 m/turn, radius 1.5 m, 31 s quintic, then 5 s hover",
    "rotor_model": "ideal thrust unless motor_time_constant_s > 0; limits from vehicle.toml",
    "plant_integrator": "RK4 on the free-flyer Lie group (pinocchio.integrate), fixed step",
}


def source_name(source) -> str:
    """How an error names a configuration file: `builtin:NAME` for the packaged ones, else
    the path as given."""
    for name, builtin in BUILTIN.items():
        if source == builtin:
            return f"builtin:{name}"
    return str(source)


def _resolve(ref: str, base: Path | None):
    if ref.startswith("builtin:"):
        name = ref.removeprefix("builtin:")
        if name not in BUILTIN:
            raise ConfigError(f"unknown builtin {ref!r}; known: {', '.join(BUILTIN)}")
        return BUILTIN[name]
    path = Path(ref)
    return path if path.is_absolute() or base is None else base / path


def gains_from_table(t: Table) -> Gains:
    k = lambda key: t.number(key, lo=0.0, hi=1e4)               # noqa: E731
    tau = lambda key: t.number(key, lo=0.0, hi=10.0)             # noqa: E731
    g = Gains(
        clik_gain=t.number("clik_gain", lo=0.0, lo_open=True, hi=1e4),
        clik_sigma_filter_tau_s=tau("clik_sigma_filter_tau_s"),
        clik_sigma_rate=t.boolean("clik_sigma_rate"),
        reference_accel_tau_s=tau("reference_accel_tau_s"),
        velocity_filter_tau_s=t.number("velocity_filter_tau_s", lo=0.0, lo_open=True, hi=10.0),
        velocity_filter_per_sample=t.boolean("velocity_filter_per_sample"),
        position_kp=k("position_kp"), position_kv=k("position_kv"),
        yaw_kp=k("yaw_kp"), yaw_kv=k("yaw_kv"),
        pitch_kp=k("pitch_kp"), pitch_kv=k("pitch_kv"),
        roll_kp=k("roll_kp"), roll_kv=k("roll_kv"),
        attitude_feedforward_tau_s=tau("attitude_feedforward_tau_s"),
        arm_kp=k("arm_kp"), arm_kv=k("arm_kv"),
    )
    t.done()
    return g


def load_gains(profile: str, path=None) -> Gains:
    source = path or BUILTIN["gains"]
    with errors_name_source(source_name(source)):
        root = Table(load_toml(source), "gains")
        if not root.has(profile):
            raise ConfigError(f"gains: no profile {profile!r}; "
                              f"profiles: {', '.join(root.keys())}")
        return gains_from_table(root.table(profile))


def load_conditions(name: str, path=None) -> Conditions:
    source = path or BUILTIN["conditions"]
    with errors_name_source(source_name(source)):
        return _conditions_from_file(name, source)


def _conditions_from_file(name: str, source) -> Conditions:
    root = Table(load_toml(source), "conditions")
    if not root.has(name):
        raise ConfigError(f"conditions: no entry {name!r}; entries: {', '.join(root.keys())}")
    t = root.table(name)
    rate = lambda key: t.number(key, lo=1.0, hi=10000.0)         # noqa: E731
    c = Conditions(
        control_rate_hz=rate("control_rate_hz"),
        pose_rate_hz=rate("pose_rate_hz"),
        joint_rate_hz=rate("joint_rate_hz"),
        sensor_noise=t.boolean("sensor_noise"),
        inertia_scale=t.number("inertia_scale", lo=0.1, hi=10.0),
        scale_gravity=t.boolean("scale_gravity", False),
    )
    t.done()
    for field in ("pose_rate_hz", "joint_rate_hz"):
        ratio = c.control_rate_hz / getattr(c, field)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(f"conditions.{name}.{field}: must divide control_rate_hz "
                              f"({c.control_rate_hz} Hz) a whole number of times")
    return c


def load_scenario(path=None) -> Scenario:
    source = path or BUILTIN["paper_helix"]
    with errors_name_source(source_name(source)):
        return _scenario_from_file(source)


def _scenario_from_file(source) -> Scenario:
    root = Table(load_toml(source), "scenario")
    name = root.string("name")
    duration = root.number("duration_s", lo=0.0, lo_open=True, hi=1e5)
    ini = root.table("initial")
    p0 = ini.vector("p_world_m", 3)
    e0 = ini.vector("euler_zyx_rad", 3, lo=-math.pi, hi=math.pi)
    q0 = ini.vector("q_joint_rad", N_JOINTS, lo=-2 * math.pi, hi=2 * math.pi)
    ini.done()
    t = root.table("trajectory")
    kind = t.string("type", choices=("helix", "waypoints"))
    law = t.string("time_law", "quintic", choices=("quintic", "linear"))
    start = t.number("start_s", 0.0, lo=0.0, hi=duration)
    if kind == "helix":
        traj = Trajectory(
            type=kind, time_law=law, start_s=start,
            move_duration_s=t.number("move_duration_s", lo=0.0, lo_open=True, hi=duration - start),
            radius_m=t.number("radius_m", lo=0.0, hi=1e3),
            pitch_m_per_turn=t.number("pitch_m_per_turn", lo=-1e3, hi=1e3),
            turns=t.number("turns", lo=0.0, hi=1e3),
            ee_euler_change_rad=t.vector("ee_euler_change_rad", 3, (0.0, 0.0, 0.0),
                                         lo=-math.pi, hi=math.pi),
        )
    else:
        rows = t._get("waypoints", None)
        if not isinstance(rows, list) or len(rows) < 1:
            raise ConfigError("scenario.trajectory.waypoints: must be a list of rows "
                              "[t_s, dx, dy, dz, dyaw, dpitch, droll]")
        wp = t.matrix("waypoints", len(rows), 7)
        times = [start] + [r[0] for r in wp]
        if any(b <= a for a, b in zip(times, times[1:])) or times[-1] > duration:
            raise ConfigError("scenario.trajectory.waypoints: times must increase after start_s "
                              f"and end by duration_s ({duration})")
        traj = Trajectory(type=kind, time_law=law, start_s=start,
                          move_duration_s=times[-1] - start, waypoints=wp)
    t.done()
    root.done()
    return Scenario(name, duration, p0, e0, q0, traj)


@dataclass(frozen=True)
class _RunFields:
    """What the run file's own table holds (the files it names are read later)."""
    refs: dict[str, str]
    gains_name: str
    conditions_name: str
    seed: int
    plant_rate_hz: float
    divergence: Divergence
    wire: WireConfig
    faults: Faults


def _run_fields(root: Table) -> _RunFields:
    refs = {
        "vehicle": root.string("vehicle", "builtin:vehicle"),
        "scenario": root.string("scenario", "builtin:paper_helix"),
        "gains_file": root.string("gains_file", "builtin:gains"),
        "conditions_file": root.string("conditions_file", "builtin:conditions"),
    }
    gains_name = root.string("gains", "default")
    conditions_name = root.string("conditions", "paper")
    seed = root.integer("seed", 1, lo=0, hi=2**32 - 1)
    plant_rate = root.number("plant_rate_hz", 1000.0, lo=100.0, hi=100000.0)
    d = root.table("divergence")
    divergence = Divergence(
        ee_pos_err_m=d.number("ee_pos_err_m", 0.5, lo=0.0, lo_open=True),
        ee_rot_err_rad=d.number("ee_rot_err_rad", 1.0, lo=0.0, lo_open=True),
        tilt_rad=d.number("tilt_rad", 1.2, lo=0.0, lo_open=True, hi=math.pi / 2),
        speed_m_s=d.number("speed_m_s", 20.0, lo=0.0, lo_open=True),
    )
    d.done()
    wire = wire_from_table(root.table("wire"))
    faults = faults_from_table(root.table("faults"))
    root.done()
    return _RunFields(refs, gains_name, conditions_name, seed, plant_rate, divergence, wire,
                      faults)


def _given(overrides: dict[str, Any]) -> dict[str, Any]:
    """The overrides that carry a value (None and {} mean: not given)."""
    return {k: v for k, v in overrides.items() if v is not None and v != {}}


def _check_command_line(overrides: dict[str, Any]) -> None:
    given = _given(overrides)
    if not given:
        return
    with errors_name_source("command line"):
        fields = _run_fields(Table(given, "run"))
        if "scenario" in given:
            _resolve(fields.refs["scenario"], None)


def load_run_config(path=None, *, overrides: dict[str, Any] | None = None) -> RunConfig:
    """The run file, with CLI overrides (keys of the run file) applied before checking."""
    source = path or BUILTIN["run"]
    overrides = overrides or {}
    _check_command_line(overrides)
    base = None if path is None else Path(path).parent
    with errors_name_source(source_name(source)):
        data = dict(load_toml(source))
        for key, value in _given(overrides).items():
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                data[key] = merge_tables(data[key], value)
            else:
                data[key] = value
        run = _run_fields(Table(data, "run"))
        files = {key: _resolve(ref, base) for key, ref in run.refs.items()}
    conditions = load_conditions(run.conditions_name, files["conditions_file"])
    with errors_name_source(source_name(source)):
        _check_plant_rate(run.plant_rate_hz, conditions)
    with errors_name_source(source_name(files["vehicle"])):
        vehicle = load_vehicle(files["vehicle"])
    return RunConfig(
        vehicle=vehicle,
        scenario=load_scenario(files["scenario"]),
        gains_name=run.gains_name,
        gains=load_gains(run.gains_name, files["gains_file"]),
        conditions_name=run.conditions_name,
        conditions=conditions,
        seed=run.seed,
        plant_rate_hz=run.plant_rate_hz,
        divergence=run.divergence,
        wire=run.wire,
        faults=run.faults,
        sources={k: str(v) for k, v in run.refs.items()},
    )


def _check_plant_rate(plant_rate_hz: float, conditions: Conditions) -> None:
    ratio = plant_rate_hz / conditions.control_rate_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(f"run.plant_rate_hz: {plant_rate_hz} must be a whole multiple of the "
                          f"control rate ({conditions.control_rate_hz} Hz)")


def check_instance(wire: WireConfig, n: int) -> None:
    """`--instance N` moves the UDP ports by 10 N, the CAN port and the last byte of the
    CAN group by N: each must stay valid."""
    if n < 0:
        raise ConfigError(f"--instance {n}: must be 0 or more")
    ports = {"wire.sim_port": (wire.sim_port, 10 * n),
             "wire.controller_port": (wire.controller_port, 10 * n),
             "wire.can_port": (wire.can_port, n)}
    if wire.gcs_port:
        ports["wire.gcs_port"] = (wire.gcs_port, 10 * n)
    for field, (port, shift) in ports.items():
        if port + shift > 65535:
            raise ConfigError(f"--instance {n}: moves {field} from {port} to {port + shift}, "
                              "past 65535")
    group = wire.can_group.split(".")
    if int(group[-1]) + n > 255:
        moved = ".".join(group[:-1] + [str(int(group[-1]) + n)])
        raise ConfigError(f"--instance {n}: moves wire.can_group from {wire.can_group} to "
                          f"{moved}, not an IPv4 address")
