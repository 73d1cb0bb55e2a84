"""What a flight starts from: the plant and its sensors at the scenario's initial state,
and the scenario's desired EE trajectory (the reference both the metrics and the
controller use)."""

from __future__ import annotations

from quadarm_iface.frames import zyx_from_rotation
from quadarm_sim.plant import Plant
from quadarm_sim.sensors import SensorConfig, SensorSuite

from quadarm_sitl.config import RunConfig
from quadarm_sitl.flight.trajectory import DesiredTrajectory


def build_plant_and_sensors(cfg: RunConfig) -> tuple[Plant, SensorSuite]:
    plant = Plant(cfg.vehicle, cfg.plant_rate_hz)
    s = cfg.scenario
    plant.reset(s.initial.p_world_m, s.initial.euler_zyx_rad, s.initial.q_joint_rad)
    sensors = SensorSuite(SensorConfig(
        pose_every=cfg.ticks_per(cfg.conditions.pose_rate_hz),
        joint_every=cfg.ticks_per(cfg.conditions.joint_rate_hz),
        noise=cfg.conditions.sensor_noise,
        params=cfg.vehicle.sensors), cfg.seed)
    return plant, sensors


def desired_for_truth(cfg: RunConfig, plant: Plant) -> DesiredTrajectory:
    """The scenario's desired EE trajectory, anchored at the plant's true initial EE pose."""
    truth = plant.truth()
    return DesiredTrajectory(cfg.scenario.trajectory, truth.ee_p_world_m,
                             zyx_from_rotation(truth.ee_R_world))


def reference_for(cfg: RunConfig) -> DesiredTrajectory:
    """The desired EE trajectory a controller is given: the scenario's, anchored at the EE
    pose of the vehicle at the scenario's initial state (the same as the metrics')."""
    s = cfg.scenario
    plant = Plant(cfg.vehicle, cfg.plant_rate_hz)
    plant.reset(s.initial.p_world_m, s.initial.euler_zyx_rad, s.initial.q_joint_rad)
    return desired_for_truth(cfg, plant)
