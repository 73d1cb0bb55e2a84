"""The in-process run: plant, sensors and controller in one loop on the lockstep clock.

The reference every wire run must reproduce: tick k at t = k / control_rate, sample the
sensors, step the controller, hold its commands over the tick while the plant integrates.
"""

from __future__ import annotations

import time
from typing import Callable

from quadarm_iface.frames import zyx_from_rotation
from quadarm_sim.plant import Plant
from quadarm_sim.sensors import SensorConfig, SensorSuite

from quadarm_sitl.config import RunConfig
from quadarm_sitl.controller import PaperController
from quadarm_sitl.flight.metrics import FlightMetrics
from quadarm_sitl.flight.trajectory import DesiredTrajectory


def build_plant_and_sensors(cfg: RunConfig) -> tuple[Plant, SensorSuite]:
    plant = Plant(cfg.vehicle, cfg.plant_rate_hz)
    s = cfg.scenario
    plant.reset(s.p0_world_m, s.euler0_zyx_rad, s.q0_joint_rad)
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


def run_inproc(cfg: RunConfig, on_tick: Callable[[int, int], None] | None = None,
               trace_path=None, recorder=None,
               stop_requested: Callable[[], str | None] | None = None,
               controller=None) -> dict:
    """Fly the scenario. `stop_requested()` (a signal's name, or None) is asked at every
    tick: a stop ends the run there, the summary says `interrupted`, the log is whole.
    `controller`: anything with `step(measurements, t) -> Commands` and `internals`
    (default: the paper's controller for cfg)."""
    plant, sensors = build_plant_and_sensors(cfg)
    if controller is None:
        controller = PaperController(cfg.vehicle, cfg.gains, cfg.conditions, cfg.scenario)
    desired = desired_for_truth(cfg, plant)
    metrics = FlightMetrics(cfg.divergence)
    dt = 1.0 / cfg.conditions.control_rate_hz
    n_ticks = round(cfg.scenario.duration_s / dt)
    wall0 = time.perf_counter()
    sim_time = 0.0
    interrupted = None
    for k in range(n_ticks):
        if stop_requested and (signal_name := stop_requested()):
            interrupted = {"at_s": sim_time, "signal": signal_name}
            break
        t = k * dt
        truth = plant.truth()
        meas, _, _ = sensors.sample(k, truth)
        cmd = controller.step(meas, t)
        x_e_d, x_e_d_dot = desired(t)
        if recorder:
            recorder.truth(k, t, truth, plant.frame_tree, x_e_d, x_e_d_dot)
            recorder.commands(t, cmd, "controller")
            recorder.internals(t, controller.internals.as_dict())
        if not metrics.record(truth, x_e_d, controller.internals.clik_error, cmd):
            sim_time = t
            break
        plant.step(cmd.rotor_thrust_n, cmd.joint_torque_nm, dt)
        sim_time = t + dt
        if on_tick:
            on_tick(k, n_ticks)
    wall = time.perf_counter() - wall0
    if trace_path:
        metrics.save_trace(trace_path)
    summary = metrics.summary(sim_time, wall, cfg.to_dict())
    summary["interrupted"] = interrupted
    return summary
