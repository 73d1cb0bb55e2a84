"""The model decisions of one run (the summary's `config.model_decisions`), in words.

Built from the run's resolved configuration, so that each entry describes what was flown:
the scenario's task, the conditions' sensor rates and noise, the vehicle's arm mount,
rotors and torque limit, the plant's step. docs/model-decisions.md gives the reasons.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .run import RunConfig
    from .scenario import Scenario


def _vec(values) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def _axis(axis) -> str:
    names = {(1.0, 0.0, 0.0): "x", (0.0, 1.0, 0.0): "y", (0.0, 0.0, 1.0): "z"}
    return names.get(tuple(axis), f"axis {_vec(axis)}")


def _task(s: Scenario) -> str:
    t = s.trajectory
    if t.type == "hover":
        return f"{s.name}: hold the EE start pose for {s.duration_s:g} s"
    hover_s = s.duration_s - t.start_s - t.move_duration_s
    timing = (f"{t.move_duration_s:g} s on a {t.time_law} time law from t = {t.start_s:g} s, "
              f"then {hover_s:g} s hover ({s.duration_s:g} s in all)")
    if t.type == "helix":
        return (f"{s.name}: helix about world {_axis(t.axis_world)}, {t.turns:g} turns, "
                f"pitch {t.pitch_m_per_turn:.6g} m/turn, radius {t.radius_m:g} m, EE ZYX "
                f"angles changing by {_vec(t.ee_euler_change_rad)} rad, {timing}")
    return (f"{s.name}: {len(t.waypoints)} waypoint(s) (EE offsets from its start pose), "
            f"{timing}")


def model_decisions(run: RunConfig) -> dict[str, str]:
    """What the model of this run decides where the paper leaves points open."""
    v, c = run.vehicle, run.conditions
    arm, rotors = v.arm, v.rotors
    up, down = rotors.motor_time_constant_up_s, rotors.motor_time_constant_down_s
    return {
        "arm_mount": (f"arm base (DH frame 0) at {_vec(arm.base_offset_body_m)} m from the "
                      f"vehicle CoM in the body frame, rotated by roll, pitch, yaw "
                      f"{_vec(arm.base_rpy_body_rad)} rad"),
        "link_mass_distribution": "CoG at the middle of each DH segment, isotropic inertia",
        "ee_frame": "DH frame 5",
        "sensor_hold": (f"{c.pose_rate_hz:g} Hz pose and {c.joint_rate_hz:g} Hz joints held "
                        f"between samples (zero-order hold), control at "
                        f"{c.control_rate_hz:g} Hz"),
        "noise": ("biased Gaussian per sample: value + mean + std * N(0, 1)" if c.sensor_noise
                  else "none (sensor_noise = false)"),
        "inertia_scaling": (f"M and C xi_dot scaled by {c.inertia_scale:g}, gravity "
                            + ("scaled too" if c.scale_gravity else "exact")),
        "task": _task(run.scenario),
        "rotor_model": (("ideal thrust (f = f_cmd)" if not rotors.has_lag
                         else f"first-order motor lag, time constant {up:g} s" if up == down
                         else f"first-order motor lag, time constant {up:g} s rising, "
                              f"{down:g} s falling")
                        + f", thrust per rotor in [{rotors.thrust_min_n:g}, "
                          f"{rotors.thrust_max_n:g}] N, at the hover share of the weight "
                          "at t = 0"),
        "joint_torque_limit": (f"+-{arm.joint_torque_limit_nm:g} N m per joint (the "
                               "simulator saturates to it; within the joint bus's range)"),
        "plant_integrator": (f"RK4 on the free-flyer Lie group (pinocchio.integrate), fixed "
                             f"step {1000.0 / run.plant_rate_hz:g} ms"
                             + (", one step a control tick" if run.plant_rate_hz
                                == run.conditions.control_rate_hz else "")),
    }


def config_record(run: RunConfig) -> dict:
    """The configuration as the summary's `config` and the log's record it: the run's data
    (RunConfig.to_dict) and the model decisions it implies, in words."""
    return {**run.to_dict(), "model_decisions": model_decisions(run)}
