"""Vehicle parameters: the Pelican body, its rotors, the 5-DOF arm and its sensors' noise.

Loaded from `description/vehicle.toml` (the paper's values), `description/pelican.toml`
(a physical Pelican: the RotorS simulator's body and rotors, the paper's arm) or a user
file, checked on load (docs/vehicles.md lists every key). Immutable after loading. Two
rules tie the file to the rest of the configuration:
- the joint torque limit is the vehicle's (the simulator saturates to it) and must fit in
  the joint bus's torque signals (`firmware_iface/joint_bus.dbc`), checked here;
- the sensor rates are not the vehicle's: they are set per conditions (`pose_rate_hz`,
  `joint_rate_hz` in conditions.toml); a vehicle file that still sets them is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .tomlcheck import ConfigError, Table, load_toml

DEFAULT_VEHICLE_TOML = resources.files("quadarm_sim") / "description" / "vehicle.toml"
PELICAN_VEHICLE_TOML = resources.files("quadarm_sim") / "description" / "pelican.toml"
N_JOINTS = 5
NO_LIMIT_N = 1.0e6      # a thrust limit of this magnitude or more means: no limit


@dataclass(frozen=True)
class BodyParams:
    mass_kg: float
    inertia_diag_kg_m2: tuple[float, float, float]


@dataclass(frozen=True)
class RotorParams:
    arm_length_m: float          # l in eq. (15)
    thrust_coeff_n_s2: float     # gamma_t
    drag_coeff_n_m_s2: float     # gamma_d
    thrust_min_n: float
    thrust_max_n: float
    motor_time_constant_up_s: float     # first-order lag while the thrust rises (0 = ideal)
    motor_time_constant_down_s: float   # ... while it falls (0 = ideal)

    @property
    def drag_to_thrust_m(self) -> float:
        """c = gamma_d / gamma_t of eq. (15): yaw torque per newton of thrust."""
        return self.drag_coeff_n_m_s2 / self.thrust_coeff_n_s2

    @property
    def has_limits(self) -> bool:
        """Whether a thrust limit binds: one of magnitude NO_LIMIT_N (1e6 N) or more is none."""
        return abs(self.thrust_min_n) < NO_LIMIT_N or abs(self.thrust_max_n) < NO_LIMIT_N

    @property
    def has_lag(self) -> bool:
        """Whether the thrust lags the command (either time constant above 0)."""
        return self.motor_time_constant_up_s > 0.0 or self.motor_time_constant_down_s > 0.0


@dataclass(frozen=True)
class ArmParams:
    base_offset_body_m: tuple[float, float, float]
    base_rpy_body_rad: tuple[float, float, float]
    dh: tuple[tuple[float, float, float, float], ...]   # rows [d, theta_offset, a, alpha]
    link_mass_kg: tuple[float, ...]
    link_inertia_kg_m2: tuple[float, ...]
    joint_limit_rad: float
    joint_torque_limit_nm: float


@dataclass(frozen=True)
class SensorParams:
    """The noise of each sample (value + mean + std N(0, 1)); the rates are the run's
    conditions (quadarm_sitl/data/conditions.toml)."""
    position_noise_mean_m: float
    position_noise_std_m: float
    attitude_noise_mean_rad: float
    attitude_noise_std_rad: float
    joint_noise_mean_rad: float
    joint_noise_std_rad: float


@dataclass(frozen=True)
class AeroParams:
    """The drag model's coefficients (sim.aero); all 0: the vehicle feels no air."""
    body_drag_n_s2_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)   # per body axis
    rotor_drag_n_s_m: float = 0.0        # k_drag, N per (m/s) per (rad/s)
    rolling_moment_n_s: float = 0.0      # k_roll, N m per (m/s) per (rad/s)
    rotor_height_m: float = 0.0          # the hubs' height above the CoM (body z)


@dataclass(frozen=True)
class VehicleParams:
    body: BodyParams
    rotors: RotorParams
    arm: ArmParams
    sensors: SensorParams
    gravity_m_s2: float
    aero: AeroParams = AeroParams()

    @property
    def total_mass_kg(self) -> float:
        return self.body.mass_kg + sum(self.arm.link_mass_kg)

    @property
    def hover_thrust_n(self) -> float:
        """Each rotor's share of the weight, m g / 4 (the start's, the failsafe's)."""
        return self.total_mass_kg * self.gravity_m_s2 / 4.0


_RATES_OF_THE_CONDITIONS = ("pose_rate_hz", "joint_rate_hz")


def _check_torque_limit_fits_the_joint_bus(limit_nm: float) -> None:
    """The simulator saturates joint torques to the vehicle's limit; for that limit to mean
    the same in process and over the wire, the joint bus must carry every torque up to it."""
    from quadarm_iface.joint_bus import torque_range_nm     # the DBC, read once

    lo, hi = torque_range_nm()
    if not (lo <= -limit_nm and limit_nm <= hi):
        raise ConfigError(
            f"vehicle.arm.joint_torque_limit_nm: {limit_nm!r} N m is beyond what the joint bus "
            f"carries ([{lo}, {hi}] N m, the Tau signals of firmware_iface/joint_bus.dbc): "
            f"set at most {min(-lo, hi)!r}, or widen those signals")


def _refuse_the_single_time_constant(r: Table) -> None:
    """The one motor time constant became two (rising, falling thrust): a file that still
    sets the old key is told which keys replace it, not that the key is unknown."""
    if "motor_time_constant_s" in r.keys():     # not a key to suggest for a typo
        raise ConfigError(
            "vehicle.rotors.motor_time_constant_s: replaced by motor_time_constant_up_s and "
            "motor_time_constant_down_s (the first-order lag while the thrust rises and while "
            "it falls, s; 0 = ideal): set both (to the old value for the old model)")


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    return vehicle_from_dict(load_toml(DEFAULT_VEHICLE_TOML if path is None else path))


def vehicle_from_dict(data: dict) -> VehicleParams:
    root = Table(data, "vehicle")
    b = root.table("body")
    body = BodyParams(b.number("mass_kg", lo=0.0, lo_open=True),
                      b.vector("inertia_diag_kg_m2", 3, lo=1e-9))
    b.done()
    r = root.table("rotors")
    _refuse_the_single_time_constant(r)
    rotors = RotorParams(
        arm_length_m=r.number("arm_length_m", lo=0.0, lo_open=True, hi=10.0),
        thrust_coeff_n_s2=r.number("thrust_coeff_n_s2", lo=0.0, lo_open=True),
        drag_coeff_n_m_s2=r.number("drag_coeff_n_m_s2", lo=0.0, lo_open=True),
        thrust_min_n=r.number("thrust_min_n"),
        thrust_max_n=r.number("thrust_max_n"),
        motor_time_constant_up_s=r.number("motor_time_constant_up_s", 0.0, lo=0.0, hi=1.0),
        motor_time_constant_down_s=r.number("motor_time_constant_down_s", 0.0, lo=0.0, hi=1.0),
    )
    if rotors.thrust_min_n >= rotors.thrust_max_n:
        raise ConfigError("vehicle.rotors.thrust_min_n: must be below vehicle.rotors.thrust_max_n")
    r.done()
    a = root.table("arm")
    arm = ArmParams(
        base_offset_body_m=a.vector("base_offset_body_m", 3, lo=-5.0, hi=5.0),
        base_rpy_body_rad=a.vector("base_rpy_body_rad", 3, lo=-2 * math.pi, hi=2 * math.pi),
        dh=a.matrix("dh", N_JOINTS, 4),
        link_mass_kg=a.vector("link_mass_kg", N_JOINTS, lo=1e-9),
        link_inertia_kg_m2=a.vector("link_inertia_kg_m2", N_JOINTS, lo=1e-12),
        joint_limit_rad=a.number("joint_limit_rad", math.pi, lo=0.0, lo_open=True, hi=2 * math.pi),
        joint_torque_limit_nm=a.number("joint_torque_limit_nm", lo=0.0, lo_open=True),
    )
    _check_torque_limit_fits_the_joint_bus(arm.joint_torque_limit_nm)
    a.done()
    s = root.table("sensors")
    for key in _RATES_OF_THE_CONDITIONS:
        if key in s.keys():
            raise ConfigError(
                f"vehicle.sensors.{key}: not a vehicle field: the sensor rates are set per "
                f"conditions ({key} in quadarm_sitl/data/conditions.toml, or the file named by "
                "the run's conditions_file); remove it from the vehicle file")
    sensors = SensorParams(
        position_noise_mean_m=s.number("position_noise_mean_m", 0.0, lo=-1.0, hi=1.0),
        position_noise_std_m=s.number("position_noise_std_m", 0.0, lo=0.0, hi=1.0),
        attitude_noise_mean_rad=s.number("attitude_noise_mean_rad", 0.0, lo=-1.0, hi=1.0),
        attitude_noise_std_rad=s.number("attitude_noise_std_rad", 0.0, lo=0.0, hi=1.0),
        joint_noise_mean_rad=s.number("joint_noise_mean_rad", 0.0, lo=-1.0, hi=1.0),
        joint_noise_std_rad=s.number("joint_noise_std_rad", 0.0, lo=0.0, hi=1.0),
    )
    s.done()
    g = root.table("gravity")
    gravity = g.number("g_m_s2", 9.81, lo=0.0, hi=100.0)
    g.done()
    aero = AeroParams()
    if root.has("aero"):
        w = root.table("aero")
        aero = AeroParams(
            body_drag_n_s2_m2=w.vector("body_drag_n_s2_m2", 3, (0.0, 0.0, 0.0), lo=0.0, hi=100.0),
            rotor_drag_n_s_m=w.number("rotor_drag_n_s_m", 0.0, lo=0.0, hi=1.0),
            rolling_moment_n_s=w.number("rolling_moment_n_s", 0.0, lo=0.0, hi=1.0),
            rotor_height_m=w.number("rotor_height_m", 0.0, lo=-5.0, hi=5.0))
        w.done()
    root.done()
    return VehicleParams(body, rotors, arm, sensors, gravity, aero)
