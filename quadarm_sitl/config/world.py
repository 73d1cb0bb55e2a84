"""A scenario's world (docs/scenarios.md, "The world"): `[wind]` (with `[wind.gusts]` and
`[[wind.changes]]`), `[payload]`, `[surface]` and `[[pushes]]`, checked on load into the
plant's `WorldSpec` (quadarm_sim.world_spec). Every limit of these keys is stated here,
once."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from quadarm_sim.contact import PUSH_TARGETS, Push, Surface
from quadarm_sim.tomlcheck import ConfigError, Table, shown
from quadarm_sim.wind import DrydenGusts, WindChange, WindParams
from quadarm_sim.world_spec import EE_REFERENCE_AT_GRASP, GRASP_TOLERANCE_M, Payload, WorldSpec

MAX_WIND_M_S = 50.0
MAX_GUST_INTENSITY_M_S = 20.0
MAX_LENGTH_SCALE_M = 1.0e4
MIN_GUST_SPEED_M_S = 1.0        # the default V of the Dryden filters is at least this
MAX_PAYLOAD_KG = 100.0
MAX_GRASP_TOLERANCE_M = 1.0
MAX_POSITION_M = 1.0e4          # a place in the world, each coordinate
MAX_FORCE_N = 1.0e3
MAX_TORQUE_NM = 1.0e2
MAX_STIFFNESS_N_M = 1.0e6
MAX_DAMPING_N_S_M = 1.0e4
MAX_FRICTION = 2.0


def world_from(root: Table, duration_s: float) -> WorldSpec:
    """The world tables of the scenario file `root` (each optional)."""
    return WorldSpec(
        wind=_wind(root.table("wind"), duration_s) if root.has("wind") else None,
        payload=_payload(root.table("payload"), duration_s) if root.has("payload") else None,
        surface=_surface(root.table("surface")) if root.has("surface") else None,
        pushes=_pushes(root, duration_s))


def _wind_vector(t: Table, key: str, default=None) -> tuple[float, float, float]:
    v = t.vector(key, 3, default, lo=-MAX_WIND_M_S, hi=MAX_WIND_M_S)
    if float(np.linalg.norm(v)) > MAX_WIND_M_S:
        raise ConfigError(f"{t.path}.{key}: {shown(t.raw(key, default))} is faster than "
                          f"{MAX_WIND_M_S:g} m/s")
    return v


def _wind(t: Table, duration_s: float) -> WindParams:
    mean = _wind_vector(t, "mean_world_m_s", (0.0, 0.0, 0.0))
    drag = t.boolean("drag", True)
    changes = _rows(t, "changes", duration_s, _wind_change, ordered=True)
    gusts = None
    if t.has("gusts"):
        g = t.table("gusts")
        # the field is carried past at the wind's speed: the fastest mean the file gives
        default_speed = max([MIN_GUST_SPEED_M_S, float(np.linalg.norm(mean))]
                            + [float(np.linalg.norm(c.to_world_m_s)) for c in changes])
        gusts = DrydenGusts(
            intensity_m_s=g.vector("intensity_m_s", 3, lo=0.0, hi=MAX_GUST_INTENSITY_M_S),
            length_scale_m=g.vector("length_scale_m", 3, lo=1e-3, hi=MAX_LENGTH_SCALE_M),
            speed_m_s=g.number("speed_m_s", default_speed, lo=0.0, lo_open=True,
                               hi=MAX_WIND_M_S))
        g.done()
    t.done()
    return WindParams(mean, changes, gusts, drag)


def _wind_change(t: Table, duration_s: float) -> WindChange:
    return WindChange(at_s=t.number("at_s", lo=0.0, hi=duration_s),
                      to_world_m_s=_wind_vector(t, "to_world_m_s"),
                      ramp_s=t.number("ramp_s", 0.0, lo=0.0, hi=duration_s))


def _rows(t: Table, key: str, duration_s: float, make, ordered: bool = False) -> tuple:
    """An array of tables ([[...]]), each made by `make`; `ordered`: their at_s increasing."""
    rows = t.raw(key, [])
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ConfigError(f"{t.path}.{key}: must be an array of tables, each [[{key}]] "
                          "in the file")
    out, previous = [], -math.inf
    for i, row in enumerate(rows):
        sub = Table(row, f"{t.path}.{key}.{i}")
        item = make(sub, duration_s)
        sub.done()
        if ordered and item.at_s <= previous:
            raise ConfigError(f"{sub.path}.at_s: {item.at_s:g} is not after the change "
                              f"before's {previous:g}: times must increase")
        previous = item.at_s
        out.append(item)
    return tuple(out)


def _payload(t: Table, duration_s: float) -> Payload:
    grasp = t.number("grasp_s", 0.0, lo=0.0, hi=duration_s)
    release = (t.number("release_s", lo=0.0, lo_open=True, hi=duration_s)
               if t.has("release_s") else math.inf)                 # none: held to the end
    if release <= grasp:
        raise ConfigError(f"{t.path}.release_s: {release:g} must be after "
                          f"{t.path}.grasp_s ({grasp:g})")
    p = Payload(mass_kg=t.number("mass_kg", lo=0.0, lo_open=True, hi=MAX_PAYLOAD_KG),
                position_world_m=_payload_position(t),
                grasp_s=grasp, release_s=release,
                grasp_tolerance_m=t.number("grasp_tolerance_m", GRASP_TOLERANCE_M, lo=0.0,
                                           lo_open=True, hi=MAX_GRASP_TOLERANCE_M),
                inertia_diag_kg_m2=t.vector("inertia_diag_kg_m2", 3, (0.0, 0.0, 0.0),
                                            lo=0.0, hi=10.0),
                com_ee_m=t.vector("com_ee_m", 3, (0.0, 0.0, 0.0), lo=-1.0, hi=1.0),
                told=t.boolean("told", False))
    t.done()
    return p


def _payload_position(t: Table) -> tuple[float, float, float] | str:
    """Where the payload sits: 3 numbers (world z-up), or where the EE reference is at
    the grasp time."""
    key = "position_world_m"
    value = t.raw(key, None)
    if value is None:
        return t.vector(key, 3)                          # names it missing
    if value == EE_REFERENCE_AT_GRASP:
        return EE_REFERENCE_AT_GRASP
    if not isinstance(value, list) or len(value) != 3:
        raise ConfigError(f"{t.path}.{key}: must be 3 numbers (m, world z-up) or "
                          f'"{EE_REFERENCE_AT_GRASP}", got {value!r}')
    return t.vector(key, 3, lo=-MAX_POSITION_M, hi=MAX_POSITION_M)


def unit_vector(t: Table, key: str, default=None) -> tuple[float, float, float]:
    """A direction in the world frame, given as any non-zero vector; kept as a unit one."""
    v = np.asarray(t.vector(key, 3, default, lo=-1e3, hi=1e3))
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        raise ConfigError(f"{t.path}.{key}: must be a non-zero vector, "
                          f"got {shown(t.raw(key, default))}")
    return tuple(float(x) for x in v / n)


def _surface(t: Table) -> Surface:
    s = Surface(point_world_m=t.vector("point_world_m", 3, lo=-MAX_POSITION_M,
                                       hi=MAX_POSITION_M),
                normal_world=unit_vector(t, "normal_world"),
                stiffness_n_m=t.number("stiffness_n_m", lo=0.0, lo_open=True,
                                       hi=MAX_STIFFNESS_N_M),
                damping_n_s_m=t.number("damping_n_s_m", 0.0, lo=0.0, hi=MAX_DAMPING_N_S_M),
                friction=t.number("friction", 0.0, lo=0.0, hi=MAX_FRICTION))
    t.done()
    return s


def _push(t: Table, duration_s: float) -> Push:
    return Push(at_s=t.number("at_s", lo=0.0, hi=duration_s),
                duration_s=t.number("duration_s", lo=0.0, lo_open=True, hi=duration_s),
                on=t.string("on", choices=PUSH_TARGETS),
                force_world_n=t.vector("force_world_n", 3, lo=-MAX_FORCE_N, hi=MAX_FORCE_N),
                torque_world_nm=t.vector("torque_world_nm", 3, (0.0, 0.0, 0.0),
                                         lo=-MAX_TORQUE_NM, hi=MAX_TORQUE_NM))


def _pushes(root: Table, duration_s: float) -> tuple[Push, ...]:
    return _rows(root, "pushes", duration_s, _push) if root.has("pushes") else ()


def world_to_dict(w: WorldSpec) -> dict:
    """The world's tables by the file's keys (defaults filled in), for the summary. Each
    key is the name of the field the parser above reads it into (WorldSpec, WindParams,
    DrydenGusts, WindChange, Payload, Surface, Push), so that every field is written: an
    absent table (None) and an empty array of tables are left out, a time that never
    comes (a payload's release_s, inf: held to the end) is null."""
    return _by_field(w)


def _by_field(spec) -> dict:
    return {f.name: _as_written(value) for f in dataclasses.fields(spec)
            if (value := getattr(spec, f.name)) is not None and value != ()}


def _as_written(value):
    if dataclasses.is_dataclass(value):
        return _by_field(value)
    if isinstance(value, tuple):
        return [_as_written(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return None
    return value
