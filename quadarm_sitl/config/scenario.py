"""Scenarios (data/scenarios/*.toml, or a user's file): the initial state and the desired
EE trajectory. docs/scenarios.md documents every key; the dataclasses here use the file's
own names, and `Scenario.to_dict()` (the summary's `config.scenario`) echoes the file's
keys with the defaults filled in."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadarm_sim.tomlcheck import (REQUIRED, ConfigError, Table, errors_name_source, load_toml,
                                   shown)
from quadarm_sim.vehicle import N_JOINTS
from quadarm_sim.world_spec import WorldSpec

from .files import BUILTIN, source_name
from .world import MAX_POSITION_M, unit_vector, world_from, world_to_dict

TRAJECTORY_TYPES = ("hover", "helix", "waypoints")
# The time laws each type takes, its default first.
TIME_LAWS = {"hover": (), "helix": ("quintic", "linear"),
             "waypoints": ("min_jerk", "quintic", "linear")}
# The trajectory keys each type has (beyond type and start_s): what to_dict() echoes.
TRAJECTORY_KEYS = {
    "hover": (),
    "helix": ("time_law", "move_duration_s", "radius_m", "pitch_m_per_turn", "turns",
              "ee_euler_change_rad", "axis_world", "start_direction_world"),
    "waypoints": ("time_law", "waypoints"),
}
WAYPOINT_FIELDS = ("t_s", "dx_m", "dy_m", "dz_m", "dyaw_rad", "dpitch_rad", "droll_rad")
WAYPOINT_COLUMNS = f"[{', '.join(WAYPOINT_FIELDS)}]"
ANGLE_NAMES = WAYPOINT_FIELDS[4:]         # interpolated as numbers (_check_angle_steps)


@dataclass(frozen=True)
class Trajectory:
    type: str
    start_s: float = 0.0
    time_law: str = ""
    move_duration_s: float = 0.0
    # helix
    radius_m: float = 0.0
    pitch_m_per_turn: float = 0.0
    turns: float = 0.0
    ee_euler_change_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_world: tuple[float, float, float] = (0.0, 0.0, 1.0)
    start_direction_world: tuple[float, float, float] = (1.0, 0.0, 0.0)
    # waypoints: rows WAYPOINT_COLUMNS, offsets from the EE start pose (world z-up, ZYX)
    waypoints: tuple[tuple[float, ...], ...] = ()

    def to_dict(self) -> dict:
        d = {"type": self.type, "start_s": self.start_s}
        for key in TRAJECTORY_KEYS[self.type]:
            value = getattr(self, key)
            d[key] = [list(row) for row in value] if key == "waypoints" else (
                list(value) if isinstance(value, tuple) else value)
        return d


@dataclass(frozen=True)
class Initial:
    p_world_m: tuple[float, float, float]
    euler_zyx_rad: tuple[float, float, float]
    q_joint_rad: tuple[float, ...]


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    initial: Initial
    trajectory: Trajectory
    world: WorldSpec = WorldSpec()       # wind, payload, surface, pushes (none: still air)

    def to_dict(self) -> dict:
        """The scenario by the file's keys (defaults filled in)."""
        i = self.initial
        return {"name": self.name, "description": self.description,
                "duration_s": self.duration_s,
                "initial": {"p_world_m": list(i.p_world_m),
                            "euler_zyx_rad": list(i.euler_zyx_rad),
                            "q_joint_rad": list(i.q_joint_rad)},
                "trajectory": self.trajectory.to_dict(), **world_to_dict(self.world)}


def load_scenario(path=None) -> Scenario:
    source = path or BUILTIN["paper_helix"]
    with errors_name_source(source_name(source)):
        return _scenario_from_file(source)


def _scenario_from_file(source) -> Scenario:
    root = Table(load_toml(source), "scenario")
    name = root.string("name")
    description = root.string("description", "")
    duration = root.number("duration_s", lo=0.0, lo_open=True, hi=1e5)
    ini = root.table("initial")
    initial = Initial(
        p_world_m=ini.vector("p_world_m", 3, lo=-MAX_POSITION_M, hi=MAX_POSITION_M),
        euler_zyx_rad=ini.vector("euler_zyx_rad", 3, lo=-math.pi, hi=math.pi),
        q_joint_rad=ini.vector("q_joint_rad", N_JOINTS, lo=-2 * math.pi, hi=2 * math.pi))
    ini.done()
    t = root.table("trajectory")
    kind = t.string("type", choices=TRAJECTORY_TYPES)
    start = t.number("start_s", 0.0, lo=0.0, hi=duration)
    if kind == "hover":
        traj = Trajectory(type=kind, start_s=start)
    elif kind == "helix":
        traj = _helix(t, start, duration)
    else:
        traj = _waypoints(t, start, duration)
    t.done()
    world = world_from(root, duration)
    root.done()
    return Scenario(name, description, duration, initial, traj, world)


def _time_law(t: Table, kind: str) -> str:
    laws = TIME_LAWS[kind]
    return t.string("time_law", laws[0], choices=laws)


def _helix(t: Table, start: float, duration: float) -> Trajectory:
    axis = unit_vector(t, "axis_world", Trajectory.axis_world)
    direction = unit_vector(t, "start_direction_world", Trajectory.start_direction_world)
    if abs(float(np.dot(axis, direction))) > 1e-6:
        given = {key: shown(t.raw(key, getattr(Trajectory, key)))
                 for key in ("axis_world", "start_direction_world")}
        raise ConfigError(f"{t.path}.start_direction_world: {given['start_direction_world']} "
                          f"must be perpendicular to {t.path}.axis_world {given['axis_world']}")
    return Trajectory(
        type="helix", start_s=start, time_law=_time_law(t, "helix"),
        move_duration_s=t.number("move_duration_s", lo=0.0, lo_open=True, hi=duration - start),
        radius_m=t.number("radius_m", lo=0.0, hi=1e3),
        pitch_m_per_turn=t.number("pitch_m_per_turn", 0.0, lo=-1e3, hi=1e3),
        turns=t.number("turns", lo=0.0, hi=1e3),
        ee_euler_change_rad=t.vector("ee_euler_change_rad", 3, (0.0, 0.0, 0.0),
                                     lo=-2 * math.pi, hi=2 * math.pi),
        axis_world=axis, start_direction_world=direction)


def _waypoints(t: Table, start: float, duration: float) -> Trajectory:
    law = _time_law(t, "waypoints")
    rows = t.raw("waypoints", REQUIRED)
    if not isinstance(rows, list) or len(rows) < 1:
        raise ConfigError(f"{t.path}.waypoints: must be a list of rows {WAYPOINT_COLUMNS}")
    wp = t.matrix("waypoints", len(rows), 7)
    previous_t, previous_angles = start, (0.0, 0.0, 0.0)      # the start: offset 0
    for i, row in enumerate(wp):
        where = f"{t.path}.waypoints.{i}"
        if row[0] <= previous_t:
            raise ConfigError(f"{where}: t_s {row[0]:g} is not after "
                              + (f"the row before's {previous_t:g}" if i else
                                 f"start_s ({start:g})") + ": times must increase")
        if row[0] > duration:
            raise ConfigError(f"{where}: t_s {row[0]:g} is after duration_s ({duration:g})")
        if any(abs(v) > 1e3 for v in row[1:]):
            raise ConfigError(f"{where}: offsets must be within +-1000 (m, rad), got "
                              f"{shown(rows[i][1:])}")
        _check_angle_steps(where, row[4:], previous_angles)
        previous_t, previous_angles = row[0], row[4:]
    return Trajectory(type="waypoints", start_s=start, time_law=law,
                      move_duration_s=wp[-1][0] - start, waypoints=wp)


def _check_angle_steps(where: str, angles, previous) -> None:
    """The angles are interpolated as numbers: consecutive waypoints (the start's offset 0
    before the first) less than pi apart in each, or the EE turns the long way round."""
    for name, a, b in zip(ANGLE_NAMES, angles, previous):
        if abs(a - b) >= math.pi:
            hint = (f"; angles are radians: {a:g} degrees is {math.radians(a):.4g} rad"
                    if abs(a) > 2 * math.pi else "")
            raise ConfigError(f"{where}: {name} {a:g} is {abs(a - b):.4g} rad from the "
                              f"waypoint before ({b:g}): consecutive waypoints must be less "
                              f"than pi apart in each angle (docs/scenarios.md){hint}")
