"""The run file (run.toml): what it holds, the files it names, and the resolved `RunConfig`."""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from quadarm_sim.tomlcheck import ConfigError, Table, errors_name_source, load_toml
from quadarm_sim.vehicle import NO_LIMIT_N, VehicleParams, load_vehicle

from .controller import ControllerRef, controller_ref
from .faults import Faults, faults_from_table, merge_tables
from .files import BUILTIN, resolve, source_name
from .profiles import Conditions, Gains, load_conditions, load_gains
from .scenario import Scenario, load_scenario
from .wire import WireConfig, wire_from_table


@dataclass(frozen=True)
class Divergence:
    ee_pos_err_m: float
    ee_rot_err_rad: float
    tilt_rad: float
    speed_m_s: float


@dataclass(frozen=True)
class SettledBand:
    """A stable flight is *settled* when its final EE errors (means over the run's final
    window, metrics.FINAL_WINDOW_S) are within these: it ended near the reference, not in
    a sustained oscillation."""
    ee_pos_err_m: float = 0.1
    ee_rot_err_rad: float = 0.1


@dataclass(frozen=True)
class RunConfig:
    vehicle: VehicleParams
    scenario: Scenario
    gains_name: str
    gains: Gains
    conditions_name: str
    conditions: Conditions
    seed: int
    plant_rate_hz: float | None        # None: the control rate
    divergence: Divergence
    wire: WireConfig
    faults: Faults
    sources: dict[str, str]
    controller: ControllerRef = ControllerRef("paper")
    settled: SettledBand = SettledBand()

    @property
    def dt_s(self) -> float:
        """The control tick (s), stated once: 1 / the conditions' control rate."""
        return 1.0 / self.conditions.control_rate_hz

    def ticks_per(self, rate_hz: float) -> int:
        return round(self.conditions.control_rate_hz / rate_hz)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration, JSON-ready: its data (the record the summary and
        the log keep, with the model decisions in words: config.decisions.config_record)."""
        d = asdict(self)
        d["scenario"] = self.scenario.to_dict()
        d["faults"] = self.faults.to_dict()
        if self.wire.signing_key is not None:
            d["wire"]["signing_key"] = "set (not shown)"
        return d


@dataclass(frozen=True)
class _RunFields:
    """What the run file's own table holds (the files it names are read later)."""
    refs: dict[str, str]
    controller: str
    gains_name: str
    conditions_name: str
    seed: int
    plant_rate_hz: float | None        # None: the control rate
    divergence: Divergence
    settled: SettledBand
    wire: WireConfig
    faults: Faults


def _run_fields(root: Table) -> _RunFields:
    refs = {
        "vehicle": root.string("vehicle", "builtin:vehicle"),
        "scenario": root.string("scenario", "builtin:paper_helix"),
        "gains_file": root.string("gains_file", "builtin:gains"),
        "conditions_file": root.string("conditions_file", "builtin:conditions"),
    }
    controller = root.string("controller", "paper")
    gains_name = root.string("gains", "default")
    conditions_name = root.string("conditions", "paper")
    seed = root.integer("seed", 1, lo=0, hi=2**32 - 1)
    # The plant's RK4 rate; absent: the control rate, one step a tick (docs/model-decisions.md:
    # a 250 Hz step flies the paper task within 1e-9 m of a 4 kHz one).
    plant_rate = (root.number("plant_rate_hz", lo=100.0, hi=100000.0)
                  if root.has("plant_rate_hz") else None)
    d = root.table("divergence")
    divergence = Divergence(
        ee_pos_err_m=d.number("ee_pos_err_m", 0.5, lo=0.0, lo_open=True),
        ee_rot_err_rad=d.number("ee_rot_err_rad", 1.0, lo=0.0, lo_open=True),
        tilt_rad=d.number("tilt_rad", 1.2, lo=0.0, lo_open=True, hi=math.pi / 2),
        speed_m_s=d.number("speed_m_s", 20.0, lo=0.0, lo_open=True),
    )
    d.done()
    s = root.table("settled")
    settled = SettledBand(
        ee_pos_err_m=s.number("ee_pos_err_m", SettledBand.ee_pos_err_m, lo=0.0, lo_open=True),
        ee_rot_err_rad=s.number("ee_rot_err_rad", SettledBand.ee_rot_err_rad, lo=0.0,
                                lo_open=True))
    s.done()
    wire = wire_from_table(root.table("wire"))
    faults = faults_from_table(root.table("faults"))
    root.done()
    return _RunFields(refs, controller, gains_name, conditions_name, seed, plant_rate, divergence,
                      settled, wire, faults)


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
            resolve(fields.refs["scenario"], None)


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
        files = {key: resolve(ref, base) for key, ref in run.refs.items()}
    conditions = load_conditions(run.conditions_name, files["conditions_file"])
    plant_rate_hz = (conditions.control_rate_hz if run.plant_rate_hz is None
                     else run.plant_rate_hz)
    with errors_name_source(source_name(source)):
        _check_plant_rate(plant_rate_hz, conditions)
    with errors_name_source(source_name(files["vehicle"])):
        vehicle = load_vehicle(files["vehicle"])
    with errors_name_source(source_name(source)):
        _check_full_scale_carries_the_rotor_limits(run.wire.thrust_full_scale_n, vehicle)
    return RunConfig(
        vehicle=vehicle,
        scenario=load_scenario(files["scenario"]),
        gains_name=run.gains_name,
        gains=load_gains(run.gains_name, files["gains_file"]),
        conditions_name=run.conditions_name,
        conditions=conditions,
        seed=run.seed,
        plant_rate_hz=plant_rate_hz,
        divergence=run.divergence,
        settled=run.settled,
        wire=run.wire,
        faults=run.faults,
        sources={k: str(v) for k, v in run.refs.items()},
        controller=controller_ref(run.controller, base),
    )


@functools.cache
def shipped_control_rate_hz() -> float:
    """The control rate (Hz) of the shipped run file, stated once in its conditions: the
    rate of a flight whose record names none, and the pace of the real-time tests."""
    return load_run_config().conditions.control_rate_hz


def _check_full_scale_carries_the_rotor_limits(full_scale_n: float, vehicle) -> None:
    """The vehicle's rotor limits are the only ones that act (the failsafe's saturation);
    for them to mean the same in process and over the wire, HIL_ACTUATOR_CONTROLS must
    carry every thrust up to them (as the joint bus must carry the torque limit)."""
    r = vehicle.rotors
    need = max((abs(f) for f in (r.thrust_min_n, r.thrust_max_n) if abs(f) < NO_LIMIT_N),
               default=0.0)          # a vehicle without limits: none to carry
    if need > full_scale_n:
        raise ConfigError(
            f"run.wire.thrust_full_scale_n: {full_scale_n:g} N does not carry the vehicle's "
            f"rotor limits [{r.thrust_min_n:g}, {r.thrust_max_n:g}] N (vehicle.rotors."
            f"thrust_min_n / thrust_max_n): set it to at least {need:g}, or state limits "
            "within it")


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
