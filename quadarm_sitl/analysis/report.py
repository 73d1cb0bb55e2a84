"""The flight report (Markdown), from the log alone: run facts, our numbers beside the
paper's (read from the paper's Figs. 5-10), the summary metrics, wire health when the
log has wire traffic, and the figures of `plots.write_plots` linked relative to the report.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from collections import Counter
from pathlib import Path
from urllib.parse import quote

import numpy as np

from quadarm_sitl.config import shipped_control_rate_hz
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog
from quadarm_sitl.flight.metrics import FINAL_WINDOW_S
from quadarm_sitl.flight.summary import PAPER_TASK, flew_paper_task, flown_by, paper_flew
from quadarm_sitl.units import unit_of
from .recompute import METRIC_KEYS, NO_LIMIT_N, carried_keys, rotor_limits


CAPTIONS = {
    "fig4_path3d": "Fig. 4: end-effector path, desired vs actual",
    "fig5_clik_errors": "Fig. 5: CLIK error norms (position, orientation)",
    "fig6_ee_position": "Fig. 6a: end-effector position, desired vs actual",
    "fig6_ee_orientation": "Fig. 6b: end-effector orientation (ZYX angles), desired vs actual",
    "fig7_tracking_errors": "Fig. 7: end-effector tracking errors",
    "ee_error_split": "Where the EE error comes from: the vehicle's pose error and the arm's",
    "fig8_rotor_thrusts": "Fig. 8: rotor thrusts",
    "fig9_joint_torques": "Fig. 9: joint torques",
    "fig10_inertia_norm": "Fig. 10: norm of M vs M0",
    "wire_health": "Wire health: message rates, messages per tick, command sources",
}

PAPER_EE_PEAK = 4e-2        # the paper's Fig. 7 transient peak, m and rad
# A steady state (the final EE position error) within this many times the pose sensor's
# noise (its bias plus its standard deviation, a coordinate) is at the noise level
NOISE_LEVEL_FACTOR = 2.0


# -- formatting ---------------------------------------------------------------------------
def _num(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.3g}" if 1e-2 <= abs(v) < 1e4 or v == 0 else f"{v:.2e}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_num(x) for x in v) + "]"
    return _cell(str(v))


def paper_value(v: float) -> str:
    """A paper's value as the paper's figures print it: 4e-2."""
    mantissa, exponent = f"{v:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def _finite(x) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


# -- what the log holds -------------------------------------------------------------------
def _last_time_s(log: FlightLog) -> float | None:
    rows = log.topic(T.TRUTH)
    if rows and isinstance(rows[-1][1], dict):
        return float(rows[-1][1].get("t_s", rows[-1][0] * 1e-9))
    ends = [r[-1][0] for r in log.messages.values() if r]
    return max(ends) * 1e-9 if ends else None


def _array(log: FlightLog, topic: str, key: str) -> np.ndarray:
    vals = [d[key] for _t, d in log.topic(topic) if isinstance(d, dict) and key in d]
    if not vals:
        return np.zeros((0,))
    try:
        a = np.asarray(vals, dtype=float)
    except (TypeError, ValueError):
        return np.zeros((0,))
    return a


def _thrust_percentiles(log: FlightLog) -> tuple[float, float] | None:
    f = _array(log, T.COMMANDS, "rotor_thrust_n")
    f = f[np.isfinite(f)] if f.size else f
    if not f.size:
        return None
    return float(np.percentile(f, 1)), float(np.percentile(f, 99))


def _saturation(log: FlightLog, summary: dict) -> str:
    """The vehicle's rotor limits and, per rotor, the time its command was at or beyond one
    (the summary's `rotor_saturated_s`, recomputed from the logged commands)."""
    limits = rotor_limits(log.config)
    if limits is None:
        return "none (the paper's vehicle)" if log.config.get("vehicle") else "n/a"
    lo, hi = (v if abs(v) < NO_LIMIT_N else None for v in limits)
    text = (f"{lo:g} to {hi:g} N" if lo is not None and hi is not None
            else f"min {lo:g} N (no max)" if lo is not None else f"max {hi:g} N (no min)")
    sat = summary.get("rotor_saturated_s")
    try:
        sat = [float(v) for v in sat]
    except (TypeError, ValueError):
        return text + "; saturated: n/a"
    if len(sat) != 4 or not all(map(math.isfinite, sat)):
        return text + "; saturated: n/a"
    flown = _finite(summary.get("sim_time_s"))
    share = (f" ({', '.join(f'{100 * v / flown:.0f} %' for v in sat)} of {flown:.2f} s)"
             if flown else "")
    return (text + "; saturated rotors 1-4: " + ", ".join(f"{v:.3f}" for v in sat) + " s"
            + share)


def _inertia_norm_gap(log: FlightLog) -> tuple[float, float] | None:
    """(max over the run of | ||M|| - ||M0|| | / ||M||, the time of that max)."""
    rows = [(d.get("t_s", t * 1e-9), d["M_norm"], d["M0_norm"])
            for t, d in log.topic(T.INTERNALS)
            if isinstance(d, dict) and "M_norm" in d and "M0_norm" in d]
    if not rows:
        return None
    a = np.asarray(rows, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(a[:, 1] - a[:, 2]) / np.abs(a[:, 1])
    ok = np.isfinite(rel)
    if not ok.any():
        return None
    i = int(np.argmax(np.where(ok, rel, -np.inf)))
    return float(rel[i]), float(a[i, 0])


# -- sections -----------------------------------------------------------------------------
def _run_facts(log: FlightLog, summary: dict) -> list[str]:
    run = log.metadata.get("run", {})
    cfg = log.config
    scen = cfg.get("scenario") or {}
    t_last = _last_time_s(log)
    planned = _finite(scen.get("duration_s"))
    if log.complete:
        status = "complete (the file has its summary section)"
    else:
        held = (f"up to t = {t_last:.2f} s" if t_last is not None else "no flight data")
        of = f" of {planned:.2f} s planned" if planned is not None and t_last is not None else ""
        status = (f"**cut short** (no summary section: the recording process was killed or the "
                  f"file truncated); the analysis covers what it holds, {held}{of}")
    if summary.get("stable") is True and not log.complete:
        outcome = (f"no divergence in the {_num(summary.get('sim_time_s'))} s the log holds "
                   "(how the run ended is not in the file)")
    elif summary.get("stable") is True:
        outcome = f"stable, flew {_num(summary.get('sim_time_s'))} s"
    elif summary.get("stable") is False:
        outcome = (f"**diverged** at {_num(summary.get('diverged_at_s'))} s: "
                   f"{_cell(str(summary.get('divergence_reason')))}")
    else:
        outcome = "n/a"
    started = run.get("started_wall_ns")
    try:
        started = _dt.datetime.fromtimestamp(int(started) / 1e9, _dt.timezone.utc) \
            .strftime("%Y-%m-%d %H:%M:%S UTC")
    except (TypeError, ValueError, OverflowError, OSError):
        started = "n/a"
    run_sum = log.run_summary or {}
    facts = [
        ("log file", f"`{log.path.name}`"),
        ("log", status),
        ("outcome", outcome),
        ("scenario", f"{scen.get('name', 'n/a')} ({_num(planned)} s planned; source "
                     f"{(cfg.get('sources') or {}).get('scenario', 'n/a')})"),
        ("controller", _controller_fact(cfg)),
        ("conditions", str(cfg.get("conditions_name", "n/a"))
         + (f" (control {_num((cfg.get('conditions') or {}).get('control_rate_hz'))} Hz, "
            f"pose {_num((cfg.get('conditions') or {}).get('pose_rate_hz'))} Hz, noise "
            f"{_num((cfg.get('conditions') or {}).get('sensor_noise'))}, inertia scale "
            f"{_num((cfg.get('conditions') or {}).get('inertia_scale'))})"
            if cfg.get("conditions") else "")),
        ("seed", str(run.get("seed", cfg.get("seed", "n/a")))),
        ("transport", str(run.get("transport", "n/a"))
         + (f", {run_sum['mode']}" if run_sum.get("mode") else "")),
        ("git revision", f"`{run.get('git_revision', 'n/a')}`"),
        ("recorded", started),
    ]
    try:
        pk = json.loads(run.get("packages", "{}"))
        if pk:
            facts.append(("packages", ", ".join(f"{k} {v}" for k, v in pk.items())))
    except (TypeError, ValueError):
        pass
    return ["## Run", ""] + _table(["", ""], [[k, _cell(v)] for k, v in facts]) + [""]


def _error_split_section(log: FlightLog) -> list[str]:
    """The EE error at its peaks, split into the vehicle's part and the arm's
    (quadarm_sitl.analysis.error_split); nothing for a log without the internals."""
    from quadarm_sitl.analysis.error_split import ee_error_split
    split = ee_error_split(log)
    if split is None:
        return []
    peak = split.at_peak()
    rows = [[name, f"{p['t_s']:.2f} s", _num(p["total"]), _num(p["vehicle"]), _num(p["arm"]),
             p["dominant"]]
            for name, p in (("position (m)", peak["position"]),
                            ("rotation (rad)", peak["rotation"]))]
    return (["## Where the EE error comes from", "",
             "At the peak of the EE error, the part the vehicle's pose error carries to the EE "
             "(against the pose the CLIK (16) solved for: p_r, psi_r and the tilt it took) and "
             "the arm's part (its joints off q_r); the position parts add up to the EE error "
             "exactly, the rotation angles bound it (docs/gains.md):", ""]
            + _table(["error", "at", "EE", "vehicle's part", "arm's part", "dominant"], rows)
            + [""])


def _internals_section(log: FlightLog) -> list[str]:
    """The controller's internals in the log (`/controller/internals`), by name."""
    from quadarm_sitl.analysis.internals_figures import internals_names
    names = internals_names(log)
    if not names:
        return []
    rows = [[f"`{n}`", "1 float" if size is None else f"{size} floats"]
            for n, size in names.items()]
    return (["## Controller internals", "",
             f"Logged on `{T.INTERNALS}` at each answered tick "
             "(`quadarm-sitl analyze LOG --plot-internals NAME ...` plots them):", ""]
            + _table(["name", "size"], rows) + [""])


def _controller_fact(cfg: dict) -> str:
    if paper_flew(cfg):
        return f"the paper's, gains {cfg.get('gains_name', 'n/a')}"
    ref = cfg["controller"]
    modules = "".join(f"; module `{m['name']}`, file `{m['file']}` sha256 `{m['sha256']}`"
                      for m in ref.get("modules") or ())
    return (f"`{ref['spec']}`" + (f", file `{ref['file']}` sha256 `{ref['sha256']}`"
                                  if ref.get("sha256") else " (its file was not found)")
            + modules)


def _paper_table(log: FlightLog, summary: dict) -> list[str]:
    cfg = log.config
    scen = (cfg.get("scenario") or {}).get("name")
    cond = cfg.get("conditions_name")
    gains = cfg.get("gains_name")
    stable = summary.get("stable")
    g = summary.get

    def ratio(ours, paper) -> str:
        ours = _finite(ours)
        return f"{ours / paper:.2g}x" if ours is not None else "n/a"

    tau = g("joint_torque_max_nm")
    tau = list(tau) if isinstance(tau, (list, tuple)) and len(tau) == 5 else None
    rows = []
    for fig, what, paper, pv, ours, unit in (
            ("5", "CLIK position error norm, max", "~3e-3 m", 3e-3, g("ik_pos_err_max_m"), "m"),
            ("5", "CLIK orientation error norm, max", "~9e-3 rad", 9e-3,
             g("ik_rot_err_max_rad"), "rad"),
            ("7", "EE position error, transient max", f"~{paper_value(PAPER_EE_PEAK)} m",
             PAPER_EE_PEAK, g("ee_pos_err_max_m"), "m"),
            ("7", "EE orientation error, transient max", f"~{paper_value(PAPER_EE_PEAK)} rad",
             PAPER_EE_PEAK, g("ee_rot_err_max_rad"), "rad"),
            ("7", f"EE position error, steady state (mean of the last {FINAL_WINDOW_S:g} s)",
             "~1e-3 m (order of the noise mean)", 1e-3, g("ee_pos_err_final_m"), "m"),
            ("7", f"EE orientation error, steady state (mean of the last {FINAL_WINDOW_S:g} s)",
             "~1e-3 rad (order of the noise mean)", 1e-3, g("ee_rot_err_final_rad"), "rad")):
        val = f"{_num(ours)} {unit}" if _finite(ours) is not None else "n/a"
        if "steady" in what and stable is False:
            val += " (diverged: not a steady state)"
        rows.append([fig, what, paper, val, ratio(ours, pv)])
    fmin, fmax = _finite(g("rotor_thrust_min_n")), _finite(g("rotor_thrust_max_n"))
    pct = _thrust_percentiles(log)
    thrust = (f"{fmin:.1f} to {fmax:.1f} N" if fmin is not None and fmax is not None else "n/a")
    if pct:
        thrust += f" (1-99 %: {pct[0]:.1f} to {pct[1]:.1f} N)"
    rows.append(["8", "rotor thrusts, min to max", "roughly -30 to 40 N", thrust, ""])
    rows.append(["8", "rotor thrust limits; time each rotor spent saturated",
                 "none (negative thrust allowed)", _saturation(log, summary), ""])
    if tau:
        rows.append(["9", "joint torque max abs, joints 1-3", "~1e-2 N m",
                     ", ".join(f"{v:.1e}" for v in tau[:3]) + " N m",
                     ratio(max(tau[:3]), 1e-2)])
        rows.append(["9", "joint torque max abs, joints 4-5", "~2e-3 N m",
                     ", ".join(f"{v:.1e}" for v in tau[3:]) + " N m",
                     ratio(max(tau[3:]), 2e-3)])
    else:
        rows += [["9", "joint torque max abs, joints 1-3", "~1e-2 N m", "n/a", ""],
                 ["9", "joint torque max abs, joints 4-5", "~2e-3 N m", "n/a", ""]]
    gap = _inertia_norm_gap(log)
    rows.append(["10", "max relative difference of ‖M‖ and ‖M0‖", "nearly equal",
                 f"{gap[0]:.2e} (at t = {gap[1]:.2f} s)" if gap else "n/a", ""])

    out = ["## Our numbers beside the paper's", "",
           "The paper's values are read from its Figs. 5-10: orders of magnitude, "
           "not exact numbers. They are for the 36 s helix "
           "task in paper conditions. \"ratio\" is ours / paper.", ""]
    caveats = []
    if not flew_paper_task(cfg):
        caveats.append(f"this run flew `{scen}`, not the paper's task (`builtin:{PAPER_TASK}`): "
                       "the comparison is indicative only")
    if cond != "paper":
        caveats.append(f"conditions `{cond}`, not the paper's (Remark 3: ideal conditions "
                       "lower the paper's error peaks about 10x)")
    if stable is False:
        caveats.append("the run diverged: its maxima are those of a divergence, cut at the "
                       "threshold")
    if not log.complete:
        caveats.append("the log was cut short: the numbers cover only the part it holds")
    if caveats:
        out += ["Caveats: " + "; ".join(caveats) + ".", ""]
    out += _table(["Fig.", "quantity", "paper", "this run", "ratio"], rows) + [""]
    if not paper_flew(cfg):
        return out + ["Note: a controller of your own flew; the paper's figures are its "
                      "controller's, for comparison.", ""]
    out += ["Note: the paper's plant was, in effect, fully actuated: its numbers are "
            "reproduced only if the 3-D force u_f is applied straight to the vehicle. Our "
            "plant is the physical, underactuated vehicle (thrust only along z_b, so it must "
            "tilt before it accelerates): with it, the paper's Table II gains diverge within "
            "about 5 s, and the `default` gain profile keeps the paper's controller "
            "structure with gains that give a stable cascade; on the paper's task its "
            "transient EE error peak is set by the underactuated dynamics. See "
            "`docs/gains.md` in the repository."
            + (" This run uses the Table II gains (`table2`), which are expected to diverge "
               "on this plant." if gains == "table2" else "")
            + " " + _this_run(cfg, summary), ""]
    return out


def _this_run(cfg: dict, summary: dict) -> str:
    """The run's own transient peak and steady state, in words that follow its numbers."""
    if summary.get("stable") is False:
        return (f"This run diverged at {_num(summary.get('diverged_at_s'))} s: its peak is "
                "the divergence's, and it has no steady state.")
    peaks = [(_finite(summary.get(k)), unit)
             for k, unit in (("ee_pos_err_max_m", "m"), ("ee_rot_err_max_rad", "rad"))]
    if any(peak is None for peak, _u in peaks):
        return "This run has no EE error to judge."
    paper = paper_value(PAPER_EE_PEAK)
    against = " and ".join(f"{_num(peak)} {unit} ({'above' if peak > PAPER_EE_PEAK else 'within'}"
                           f" the paper's ~{paper} {unit})" for peak, unit in peaks)
    return (f"This run: the transient EE errors peak at {against}; "
            + _steady_state(cfg, summary))


def _steady_state(cfg: dict, summary: dict) -> str:
    """The steady state (the final EE errors) against the pose sensor's noise."""
    pos, rot = (_finite(summary.get(k)) for k in ("ee_pos_err_final_m", "ee_rot_err_final_rad"))
    if pos is None or rot is None:
        return "the steady state is n/a."
    window = min(FINAL_WINDOW_S, _finite(summary.get("sim_time_s")) or FINAL_WINDOW_S)
    held = (f"the steady state (the mean of the last {window:g} s) is {1e3 * pos:.1f} mm / "
            f"{1e3 * rot:.1f} mrad")
    noise = _position_noise_m(cfg)
    if noise is None:
        return held + ", in conditions without sensor noise."
    bias, std = noise
    sensor = (f"the pose sensor's position noise ({1e3 * bias:g} mm bias + {1e3 * std:g} mm "
              "standard deviation a coordinate)")
    if pos <= NOISE_LEVEL_FACTOR * (bias + std):
        return (held + ": its position error at the noise level, within "
                f"{NOISE_LEVEL_FACTOR:g}x {sensor}.")
    acted = (" The world acted on this flight: its rows are in the summary metrics below."
             if isinstance(summary.get("world"), dict) else "")
    return (held + f": its position error {pos / (bias + std):.0f}x {sensor}, above the "
            "noise level." + acted)


def _position_noise_m(cfg: dict) -> tuple[float, float] | None:
    """The pose sensor's position noise a coordinate (|bias|, standard deviation) [m] of
    the flown vehicle; None in conditions without sensor noise."""
    if not (cfg.get("conditions") or {}).get("sensor_noise"):
        return None
    sensors = (cfg.get("vehicle") or {}).get("sensors") or {}
    bias = _finite(sensors.get("position_noise_mean_m"))
    std = _finite(sensors.get("position_noise_std_m"))
    return None if bias is None or std is None else (abs(bias), std)


def _metrics_table(log: FlightLog, summary: dict) -> list[str]:
    own = log.run_summary or {}
    keys = list(METRIC_KEYS) + ["wall_time_s", "rtf", "log_complete"]
    keys += [k for k in summary if k not in keys and k != "config"
             and not isinstance(summary[k], dict)]
    carried = set(carried_keys(summary))
    rows = []
    for k in keys:
        if k not in summary:
            continue
        v = summary[k]
        unit = unit_of(k) if not isinstance(v, (bool, str)) and v is not None else ""
        if k == "rtf":
            unit = "x real time" if _finite(v) is not None else ""
        row = [f"`{k}`", f"{_num(v)} {unit}".strip() + (" (carried)" if k in carried else "")]
        if own:
            row.append(_same(v, own[k]) if k in own else "")
        rows.append(row)
    rows += _world_rows(summary.get("world"), own.get("world"), bool(own))
    header = ["metric", "from the log"] + (["the run's own summary"] if own else [])
    out = ["## Summary metrics", "",
           "Recomputed from the log alone (`quadarm_sitl.analysis.recompute`); EE errors are "
           "ground truth against the desired pose, the orientation error is the norm of the "
           "wrapped difference of the ZYX angles; \"final\" values are means over the last "
           f"{FINAL_WINDOW_S:g} s of the run (the whole run when it is shorter). Values "
           "marked (carried) no record of the log holds (the wall clock, the processes' "
           "counters): they are the run's own summary's, from the log's metadata."
           + ("" if own else " The log has no run summary to compare with (cut short)."), ""]
    return out + _table(header, rows) + [""]


def _world_rows(world, own_world, compared: bool) -> list[list[str]]:
    """A row for each key of the summary's `world` (what the world did: the wind, the
    contact force, the payload held, the pushes), as `world.KEY`; none in still air."""
    if not isinstance(world, dict):
        return []
    rows = []
    for k, v in world.items():
        row = [f"`world.{k}`", f"{_num(v)} {unit_of(k)}".strip()]
        if compared:
            row.append(_same(v, own_world[k]) if isinstance(own_world, dict)
                       and k in own_world else "")
        rows.append(row)
    return rows


def _same(ours, theirs) -> str:
    """The run's own value, flagged when the log's recomputation differs from it."""
    a, b = np.asarray(ours if ours is not None else np.nan, dtype=object), \
        np.asarray(theirs if theirs is not None else np.nan, dtype=object)
    try:
        fa, fb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        same = fa.shape == fb.shape and bool(np.all(
            np.isclose(fa, fb, rtol=1e-6, atol=0.0) | (np.isnan(fa) & np.isnan(fb))))
    except (TypeError, ValueError):
        same = str(ours) == str(theirs)
    return _num(theirs) + ("" if same else " (**differs**)")


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, object]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flatten(v, key + ".")
        else:
            out.append((key, v))
    return out


def _wire_section(log: FlightLog) -> list[str]:
    if not any(log.topic(t) for t in T.WIRE):
        return []
    t_last = _last_time_s(log)
    duration = (t_last or 0.0) + 1.0 / float(
        (log.config.get("conditions") or {}).get("control_rate_hz", shipped_control_rate_hz()))
    rows = []
    for topic in T.WIRE_TRAFFIC:
        msgs = log.topic(topic)
        names = Counter((d.get("name") if isinstance(d, dict) else None) or "undecoded"
                        for _t, d in msgs)
        rows.append([f"`{topic}`", "all", str(len(msgs)),
                     f"{len(msgs) / duration:.1f}" if duration > 0 else "n/a"])
        for name, n in sorted(names.items()):
            rows.append(["", _cell(name), str(n),
                         f"{n / duration:.1f}" if duration > 0 else "n/a"])
    out = ["## Wire health", "",
           f"Messages logged per topic and per message (mean rates over the "
           f"{duration:.2f} s of log time).", ""]
    out += _table(["topic", "message", "count", "mean rate [1/s]"], rows) + [""]
    events = [d for _t, d in log.topic(T.WIRE_EVENTS) if isinstance(d, dict)]
    kinds = Counter(str(d.get("event")) for d in events)
    if events:
        out += ["Wire events: " + ", ".join(f"{n} x `{k}`" for k, n in sorted(kinds.items()))
                + "."]
        for d in events:
            if d.get("event") == "failsafe":
                det = d.get("detail") or {}
                out += [f"Failsafe engaged at {_num(det.get('engaged_at_s', d.get('t_s')))} s: "
                        f"{_cell(str(det.get('reason', '')))} "
                        f"(commands {_num(det.get('commands_age_s'))} s old; "
                        f"{_cell(str(det.get('action', '')))})."]
                break
        out += [""]
    else:
        out += ["Wire events: none logged (no re-sends, no failsafe).", ""]
    sources = Counter(str(d.get("source")) for _t, d in log.topic(T.COMMANDS)
                      if isinstance(d, dict) and "source" in d)
    if sources:
        out += ["Applied commands by source: "
                + ", ".join(f"{k} {n}" for k, n in sorted(sources.items())) + " ticks.", ""]
    wire = (log.run_summary or {}).get("wire")
    if isinstance(wire, dict) and wire:
        out += ["The run's own wire counters (its summary):", ""]
        out += _table(["counter", "value"],
                      [[f"`{k}`", _num(v)] for k, v in _flatten(wire)]) + [""]
    return out


def _figures(plots: list[Path], out_dir: Path) -> list[str]:
    out = ["## Figures", ""]
    if not plots:
        return out + ["No figure: the log holds none of the topics they need.", ""]
    for p in plots:
        p = Path(p)
        rel = Path(os.path.relpath(p.resolve(), out_dir.resolve())).as_posix()
        caption = CAPTIONS.get(p.stem, p.stem)
        out += [f"### {caption}", "", f"![{caption}]({quote(rel)})", ""]
    return out


def write_report(log: FlightLog, summary: dict, plots: list[Path], out_dir: Path) -> Path:
    """Write out_dir/report.md and return its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summary or {}
    scen = (log.config.get("scenario") or {}).get("name", "unknown scenario")
    lines = [f"# Flight report: {scen}, {flown_by(log.config)}, "
             f"conditions {log.config.get('conditions_name', 'n/a')}", ""]
    if not log.complete:
        lines += ["> **The log was cut short** (no summary section): everything below covers "
                  "only the part of the flight the file holds.", ""]
    lines += _run_facts(log, summary)
    lines += _paper_table(log, summary)
    lines += _metrics_table(log, summary)
    lines += _error_split_section(log)
    lines += _internals_section(log)
    lines += _wire_section(log)
    lines += _figures(plots, out_dir)
    path = out_dir / "report.md"
    path.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return path
