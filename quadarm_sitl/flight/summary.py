"""Reading, writing and printing the summary JSON."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from quadarm_sim.world_spec import GRASP_MISSED, GRASP_PENDING

from quadarm_sitl.config.controller import PAPER

PAPER_TASK = "paper_helix"      # the built-in scenario of the paper's task


def clean(value):
    """JSON has no NaN or infinity: write them as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    return value


def write_summary(summary: dict, path: str | Path) -> None:
    """Write the JSON whole or not at all (a temporary file beside it, then renamed): a
    process waiting for it (the simulator for the controller's report) never reads half.
    A path that is no regular file (/dev/stdout, a pipe) is written in place."""
    path = Path(path)
    text = json.dumps(clean(summary), indent=2) + "\n"
    if path.exists() and not path.is_file():
        path.write_text(text)
        return
    path = Path(os.path.realpath(path))          # a symlink's file, not the link
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def paper_flew(cfg: dict) -> bool:
    """The paper's controller flew, by a run's resolved config (a log of before the
    controller was recorded: it did)."""
    return (cfg.get("controller") or {"spec": PAPER}).get("spec") == PAPER


def flew_paper_task(cfg: dict) -> bool:
    """The run flew the paper's task, the built-in `paper_helix`, by its resolved config
    (a log of before the scenario's source was recorded: by the scenario's name)."""
    name = (cfg.get("scenario") or {}).get("name")
    source = (cfg.get("sources") or {}).get("scenario")
    return name == PAPER_TASK and source in (None, f"builtin:{PAPER_TASK}")


def flown_by(cfg: dict) -> str:
    """Who flew, from a run's resolved config: "gains NAME" for the paper's controller,
    else "controller SPEC (sha256 ...)": the gain profiles are the paper controller's
    only."""
    if paper_flew(cfg):
        return f"gains {cfg.get('gains_name', '?')}"
    ref = cfg["controller"]
    sha = ref.get("sha256")
    return f"controller {ref['spec']}" + (f" (sha256 {sha[:12]})" if sha else "")


def format_verdict(s: dict) -> str:
    """The flight and its verdict in one line (what `--quiet` prints)."""
    return f"{_head(s)}: {_verdict(s)}"


def _head(s: dict) -> str:
    cfg = s.get("config", {})
    return (f"quadarm-sitl: {cfg.get('scenario', {}).get('name', '?')}, "
            f"{flown_by(cfg)}, conditions {cfg.get('conditions_name', '?')}, "
            f"seed {cfg.get('seed', '?')}")


def _verdict(s: dict) -> str:
    """INTERRUPTED, CONTROLLER FAILED, STABLE (SETTLED or NOT SETTLED) or DIVERGED, and
    the numbers that say so."""
    if s.get("interrupted"):
        return f"INTERRUPTED ({s['interrupted']['signal']}) at {s['interrupted']['at_s']:.2f} s"
    if s.get("controller_failed"):
        f = s["controller_failed"]
        return f"CONTROLLER FAILED at {f['at_s']:.3f} s: {f['reason']}"
    if s["stable"] and s.get("settled", True):
        return f"STABLE, SETTLED: flew {s['sim_time_s']:.2f} s"
    if s["stable"]:
        band = (s.get("config") or {}).get("settled") or {}
        return (f"STABLE, NOT SETTLED: flew {s['sim_time_s']:.2f} s; final EE error "
                f"{1e3 * s['ee_pos_err_final_m']:.1f} mm / "
                f"{1e3 * s['ee_rot_err_final_rad']:.1f} mrad, the settled band "
                f"{1e3 * band.get('ee_pos_err_m', math.nan):.0f} mm / "
                f"{1e3 * band.get('ee_rot_err_rad', math.nan):.0f} mrad")
    return f"DIVERGED at {s['diverged_at_s']:.2f} s: {s['divergence_reason']}"


def format_summary(s: dict) -> str:
    tau = ", ".join(f"{v:.1e}" for v in s["joint_torque_max_nm"])
    lines = []
    window = f"last {min(5.0, s['sim_time_s']):g} s mean"
    wire = s.get("wire")
    if wire:
        ls = wire["lockstep"]
        lat = ls.get("reply_latency_ms", {})
        drops = sum(v.get("dropped", 0) for v in wire.values() if isinstance(v, dict))
        bad = sum(v.get("malformed", 0) for v in wire.values() if isinstance(v, dict))
        lines.append(f"  wire ({wire.get('can_interface', '?')}, {s.get('mode', '?')}): "
                     f"{ls['ticks']} ticks, "
                     f"{ls['stalls']} stalls, {ls['resends']} re-sends, {drops} dropped, "
                     f"{bad} malformed; reply latency p50 {lat.get('p50', float('nan')):.2f} ms "
                     f"p99 {lat.get('p99', float('nan')):.2f} ms")
        rt = wire.get("realtime")
        if rt:
            rates = wire.get("controller", {}).get("rates_hz", {})
            fmt = lambda v: "n/a" if v is None else f"{v:.2f}"           # noqa: E731
            lines.append(f"  real time: tick period p50 {rt['tick_period_ms'].get('p50', 0):.2f} ms "
                         f"p99 {rt['tick_period_ms'].get('p99', 0):.2f} ms, "
                         f"{rt['deadline_misses']} deadline misses; rates at the receiver: "
                         f"pose {fmt(rates.get('pose'))} Hz, joints {fmt(rates.get('joint_state'))} Hz, "
                         f"actuator controls {fmt(rt['rates_hz']['actuator_controls'])} Hz, "
                         f"torques {fmt(rt['rates_hz']['joint_torque'])} Hz")
        if s.get("failsafe"):
            f = s["failsafe"]
            lines.append(f"  FAILSAFE at {f['engaged_at_s']:.3f} s: {f['reason']} "
                         f"({f['action']})")
    return "\n".join([
        _head(s),
        f"  {_verdict(s)}  " + (f"(wall {s['wall_time_s']:.1f} s, {s['rtf']:.1f}x real time)"
                            if s.get("wall_time_s") else "(wall time unknown: log cut short)"),
        f"  EE position error    max {s['ee_pos_err_max_m'] * 1e3:7.1f} mm   "
        f"{window} {s['ee_pos_err_final_m'] * 1e3:6.2f} mm",
        f"  EE orientation error max {s['ee_rot_err_max_rad'] * 1e3:7.1f} mrad "
        f"{window} {s['ee_rot_err_final_rad'] * 1e3:6.2f} mrad",
        _clik_line(s),
        _rotor_line(s),
        f"  joint torque max     [{tau}] N m",
    ] + _world_lines(s) + lines)


def _world_lines(s: dict) -> list[str]:
    """The world's line (scenarios with wind, a payload, a surface or pushes), and the
    payload's grasp's when it has one."""
    w = s.get("world")
    if not w:
        return []
    return [f"  world                wind max {w['wind_speed_max_m_s']:.2f} m/s; contact "
            f"force max {w['contact_force_max_n']:.2f} N, mean {w['contact_force_mean_n']:.2f} N, "
            f"in contact {w['contact_time_s']:.2f} s; payload held {w['payload_held_s']:.2f} s; "
            f"push max {w['push_force_max_n']:.1f} N"] + _grasp_lines(s)


def _grasp_lines(s: dict) -> list[str]:
    w = s["world"]
    grasp = w.get("payload_grasp")
    if grasp is None:
        return []
    payload = s.get("config", {}).get("scenario", {}).get("payload", {})
    grasp_s, tolerance = payload.get("grasp_s"), payload.get("grasp_tolerance_m")
    when = "" if grasp_s is None else f" at {grasp_s:.2f} s"
    if grasp == GRASP_PENDING:
        return [f"  payload grasp        not tried{when}: the flight ended before"]
    reach = "" if tolerance is None else f" (tolerance {tolerance * 1e3:.1f} mm)"
    line = (f"  payload grasp        {'MISSED' if grasp == GRASP_MISSED else grasp}{when}: "
            f"the EE {w['payload_grasp_distance_m'] * 1e3:.1f} mm from it{reach}")
    return [line + ("; flew on without it" if grasp == GRASP_MISSED else "")]


def _rotor_line(s: dict) -> str:
    """The commanded thrust range; with the vehicle's limits and the time each rotor's
    command spent at one, when the vehicle has limits."""
    lo, hi = _n(s["rotor_thrust_min_n"]), _n(s["rotor_thrust_max_n"])
    line = f"  rotor thrust         {lo} .. {hi} N"
    limits, sat = s.get("rotor_limits_n"), s.get("rotor_saturated_s")
    if limits is None:
        return line
    times = "n/a" if sat is None else ", ".join(f"{v:.2f}" for v in sat)
    return f"{line} (limits {_n(limits[0])} .. {_n(limits[1])} N; saturated {times} s)"


def _n(value) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def _clik_line(s: dict) -> str:
    pos, rot = s.get("ik_pos_err_max_m"), s.get("ik_rot_err_max_rad")
    if pos is None or rot is None or pos != pos or rot != rot:      # None or NaN
        return "  CLIK error           n/a (the controller reports no CLIK error)"
    return f"  CLIK error           max {pos * 1e3:7.2f} mm   max {rot * 1e3:.2f} mrad"
