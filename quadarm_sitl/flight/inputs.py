"""What a flight starts from, built once: the plant and its sensors at the scenario's
initial state, and the scenario's desired EE trajectory anchored at that plant's EE pose
(the reference the controller, the metrics and the log all share); a payload placed at the
EE reference is placed from it."""

from __future__ import annotations

from typing import NamedTuple

from quadarm_sim.plant import Plant
from quadarm_sim.sensors import SensorConfig, SensorSuite
from quadarm_sim.world_spec import EE_REFERENCE_AT_GRASP

from quadarm_sitl.config import RunConfig
from quadarm_sitl.flight.trajectory import DesiredTrajectory


class FlightStart(NamedTuple):
    plant: Plant
    sensors: SensorSuite
    reference: DesiredTrajectory


def flight_start(cfg: RunConfig) -> FlightStart:
    s = cfg.scenario
    plant = Plant(cfg.vehicle, cfg.plant_rate_hz, world=s.world, seed=cfg.seed)
    plant.reset(s.initial.p_world_m, s.initial.euler_zyx_rad, s.initial.q_joint_rad)
    sensors = SensorSuite(SensorConfig(
        pose_every=cfg.ticks_per(cfg.conditions.pose_rate_hz),
        joint_every=cfg.ticks_per(cfg.conditions.joint_rate_hz),
        noise=cfg.conditions.sensor_noise,
        params=cfg.vehicle.sensors), cfg.seed)
    truth = plant.truth()
    reference = DesiredTrajectory(s.trajectory, truth.ee_p_world_m, truth.ee_euler_zyx_rad)
    payload = s.world.payload
    if payload is not None and payload.position_world_m == EE_REFERENCE_AT_GRASP:
        x_e_d, _rate = reference(payload.grasp_s)
        plant.world.place_payload(x_e_d[:3])
    return FlightStart(plant, sensors, reference)


def reference_for(cfg: RunConfig) -> DesiredTrajectory:
    """The reference of a process that flies no plant of its own (the controller
    process): anchored the same way, at the EE pose of the scenario's initial state."""
    return flight_start(cfg).reference
