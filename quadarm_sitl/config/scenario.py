"""Scenarios (data/scenarios/*.toml): the initial state and the desired EE trajectory."""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadarm_sim.tomlcheck import ConfigError, Table, errors_name_source, load_toml
from quadarm_sim.vehicle import N_JOINTS

from .files import BUILTIN, source_name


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
