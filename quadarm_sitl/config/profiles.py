"""Gain profiles (gains.toml) and simulation conditions (conditions.toml)."""

from __future__ import annotations

from dataclasses import dataclass

from quadarm_sim.tomlcheck import ConfigError, Table, did_you_mean, errors_name_source, load_toml

from .files import BUILTIN, source_name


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
    rotor_lag_lead: bool
    clik_exact_accel: bool = False
    clik_planned_tilt: bool = False
    arm_tilt_correction: bool = False
    tilt_flatness: bool = False
    flatness_vehicle_path: bool = False
    tilt_coupling: bool = False
    pose_observer: bool = False
    observer_accel_std_m_s2: float = 0.5
    observer_angular_accel_std_rad_s2: float = 5.0
    observer_accel_drift_m_s3: float = 0.0
    observer_angular_accel_drift_rad_s3: float = 0.0
    translation_adaptation_rate: float = 0.0
    position_ki: float = 0.0


@dataclass(frozen=True)
class Conditions:
    """One entry of conditions.toml: the loop rates (the only statement of the sensor
    rates), whether the sensors are noisy, and the controller's model error."""
    control_rate_hz: float
    pose_rate_hz: float
    joint_rate_hz: float
    sensor_noise: bool
    inertia_scale: float
    scale_gravity: bool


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
        rotor_lag_lead=t.boolean("rotor_lag_lead"),
        clik_exact_accel=t.boolean("clik_exact_accel", False),
        clik_planned_tilt=t.boolean("clik_planned_tilt", False),
        arm_tilt_correction=t.boolean("arm_tilt_correction", False),
        tilt_flatness=t.boolean("tilt_flatness", False),
        flatness_vehicle_path=t.boolean("flatness_vehicle_path", False),
        tilt_coupling=t.boolean("tilt_coupling", False),
        pose_observer=t.boolean("pose_observer", False),
        observer_accel_std_m_s2=t.number("observer_accel_std_m_s2", 0.5, lo=0.0, lo_open=True,
                                         hi=1e3),
        observer_angular_accel_std_rad_s2=t.number("observer_angular_accel_std_rad_s2", 5.0,
                                                   lo=0.0, lo_open=True, hi=1e4),
        observer_accel_drift_m_s3=t.number("observer_accel_drift_m_s3", 0.0, lo=0.0, hi=1e4),
        observer_angular_accel_drift_rad_s3=t.number("observer_angular_accel_drift_rad_s3",
                                                     0.0, lo=0.0, hi=1e5),
        translation_adaptation_rate=t.number("translation_adaptation_rate", 0.0, lo=0.0,
                                             hi=1e3),
        position_ki=t.number("position_ki", 0.0, lo=0.0, hi=1e4),
    )
    t.done()
    return g


def load_gains(profile: str, path=None) -> Gains:
    source = path or BUILTIN["gains"]
    with errors_name_source(source_name(source)):
        root = Table(load_toml(source), "gains")
        if not root.has(profile):
            raise ConfigError(f"gains: no profile {profile!r}"
                              f"{did_you_mean(profile, root.keys())}; "
                              f"profiles: {', '.join(root.keys())}")
        return gains_from_table(root.table(profile))


def load_conditions(name: str, path=None) -> Conditions:
    source = path or BUILTIN["conditions"]
    with errors_name_source(source_name(source)):
        return _conditions_from_file(name, source)


def _conditions_from_file(name: str, source) -> Conditions:
    root = Table(load_toml(source), "conditions")
    if not root.has(name):
        raise ConfigError(f"conditions: no entry {name!r}{did_you_mean(name, root.keys())}; "
                          f"entries: {', '.join(root.keys())}")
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
