"""Figures of a flight, from its log alone, in the manner of the paper's Figs. 4-10.

`write_plots(log, out_dir)` writes one PNG per figure whose topics the log holds and
returns their paths. Logs cut short (fewer messages) and diverged runs (a short time axis)
give shorter curves, not errors; a missing topic skips the figures that need it; a
figure that fails for any other reason is skipped with a warning, so one bad figure does
not cost the others. The wire figure is drawn only for logs with MAVLink or CAN traffic.

Conventions (those of the metrics, `quadarm_sitl.flight.metrics`): time is the sim time `t_s`
carried by each message; the EE orientation is the ZYX angles [psi, theta, phi]
(yaw, pitch, roll); the orientation error is the norm of the wrapped difference of the
ZYX angles (paper Fig. 7b).
"""

from __future__ import annotations

import warnings
from collections import Counter
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from quadarm_iface.frames import wrap_angle, zyx_from_rotation  # noqa: E402
from quadarm_sim.rotors import saturated_between as saturated  # noqa: E402

from quadarm_sitl.flightlog import topics as T  # noqa: E402
from quadarm_sitl.flightlog.reader import FlightLog  # noqa: E402

from quadarm_sitl.flight.summary import flown_by  # noqa: E402

from .recompute import NO_LIMIT_N, rotor_limits  # noqa: E402

DPI = 110
ZYX_NAMES = (r"yaw $\psi_e$", r"pitch $\theta_e$", r"roll $\phi_e$")
XYZ_NAMES = ("x", "y", "z")
_COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


# -- reading the log into arrays ----------------------------------------------------
def _rows(log: FlightLog, topic: str, *keys: str) -> list[tuple[int, dict]]:
    """The topic's rows that carry every key (a dict; skips anything else)."""
    return [(t, d) for t, d in log.topic(topic)
            if isinstance(d, dict) and all(k in d for k in keys)]


def _vec(values, width: int | None = None) -> np.ndarray:
    """Rows of numbers as a float array, non-finite values (and None) as NaN."""
    out = []
    for v in values:
        a = np.atleast_1d(np.asarray(v if v is not None else np.nan, dtype=float))
        if width is not None and a.size != width:
            a = np.full(width, np.nan)
        out.append(a)
    if not out:
        return np.zeros((0, width or 1))
    arr = np.vstack(out)
    arr[~np.isfinite(arr)] = np.nan
    return arr


def _series(log: FlightLog, topic: str, key: str, width: int | None = None):
    """(log_time_ns, t_s, values (n, width)) of one field of a JSON topic."""
    rows = _rows(log, topic, key)
    t_ns = np.array([t for t, _d in rows], dtype=np.int64)
    t_s = np.array([d.get("t_s", t * 1e-9) for t, d in rows], dtype=float)
    return t_ns, t_s, _vec([d[key] for _t, d in rows], width)


def _ee_euler(d: dict) -> list:
    if "ee_euler_zyx_rad" in d:
        return d["ee_euler_zyx_rad"]
    return list(zyx_from_rotation(np.asarray(d["ee_R_world"], float).reshape(3, 3)))


def _ee_pairs(log: FlightLog):
    """Desired and actual EE pose at the ticks both are logged for (matched on log time):
    (t_s, x_e_d (n, 6), p_e (n, 3), phi_e (n, 3))."""
    desired = {t: d["x_e_d"] for t, d in _rows(log, T.DESIRED_EE, "x_e_d")}
    t_s, xd, p, e = [], [], [], []
    for t, d in _rows(log, T.TRUTH, "ee_p_world_m"):
        if t not in desired or ("ee_euler_zyx_rad" not in d and "ee_R_world" not in d):
            continue
        t_s.append(d.get("t_s", t * 1e-9))
        xd.append(desired[t])
        p.append(d["ee_p_world_m"])
        e.append(_ee_euler(d))
    return np.array(t_s, dtype=float), _vec(xd, 6), _vec(p, 3), _vec(e, 3)


def _diverged_at(log: FlightLog) -> float | None:
    run = log.run_summary or {}
    t = run.get("diverged_at_s")
    return float(t) if isinstance(t, (int, float)) else None


# -- figure helpers ---------------------------------------------------------------------
def _finish(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _mark_divergence(ax, t_div: float | None) -> None:
    if t_div is not None:
        ax.axvline(t_div, color="red", ls=":", lw=1.2, label=f"diverged at {t_div:.2f} s")


def _time_axes(ax, t: np.ndarray) -> None:
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)
    if t.size and np.isfinite(t).any():
        lo, hi = float(np.nanmin(t)), float(np.nanmax(t))
        if hi > lo:
            ax.set_xlim(lo, hi)


def _title(log: FlightLog) -> str:
    cfg = log.config
    scen = (cfg.get("scenario") or {}).get("name", "?")
    parts = [scen, flown_by(cfg),
             f"conditions {cfg.get('conditions_name', '?')}",
             f"seed {log.metadata.get('run', {}).get('seed', cfg.get('seed', '?'))}"]
    if not log.complete:
        parts.append("log cut short")
    return ", ".join(parts)


# -- the figures ------------------------------------------------------------------------
def fig4_path3d(log: FlightLog, out: Path) -> Path | None:
    t, xd, p, _e = _ee_pairs(log)
    if not t.size:
        return None
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)
    fig = plt.figure(figsize=(7.0, 6.0))
    ax = fig.add_subplot(projection="3d")
    ax.plot(xd[:, 0], xd[:, 1], xd[:, 2], "--", color=_COLORS[0], lw=1.5, label="desired")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "-", color=_COLORS[1], lw=1.0, label="actual")
    ax.scatter(*p[0], color="green", s=25, label="start")
    ax.scatter(*p[-1], color="black", marker="x", s=30, label=f"end (t = {t[-1]:.2f} s)")
    both = np.vstack([xd[:, :3], p])
    span = np.nanmax(both, axis=0) - np.nanmin(both, axis=0)
    if np.all(np.isfinite(span)):
        ax.set_box_aspect(tuple(np.maximum(span, 0.05 * max(float(span.max()), 1e-3))))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("Fig. 4: end-effector path, desired vs actual\n" + _title(log), fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    return _finish(fig, out / "fig4_path3d.png")


def _desired_vs_actual(t, desired, actual, ylabels, title: str, path: Path) -> Path:
    """One panel per component: desired dashed, actual solid (Fig. 6 of the paper)."""
    fig, axes = plt.subplots(len(ylabels), 1, figsize=(8.0, 7.0), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, desired[:, i], "--", color=_COLORS[0], lw=1.5, label="desired")
        ax.plot(t, actual[:, i], "-", color=_COLORS[1], lw=1.0, label="actual")
        ax.set_ylabel(ylabels[i])
        _time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
    for ax in axes[:-1]:
        ax.set_xlabel("")
    axes[0].set_title(title, fontsize=10)
    return _finish(fig, path)


def fig6_ee_position(log: FlightLog, out: Path) -> Path | None:
    t, xd, p, _e = _ee_pairs(log)
    if not t.size:
        return None
    ylabels = [f"$p_{{e,{n}}}$ [m]" for n in XYZ_NAMES]
    return _desired_vs_actual(t, xd[:, :3], p, ylabels,
                              "Fig. 6a: end-effector position, world frame\n" + _title(log),
                              out / "fig6_ee_position.png")


def fig6_ee_orientation(log: FlightLog, out: Path) -> Path | None:
    t, xd, _p, e = _ee_pairs(log)
    if not t.size:
        return None
    # unwrapped for display (a yaw near +-pi would otherwise jump by 2 pi)
    ed = np.unwrap(np.nan_to_num(xd[:, 3:]), axis=0)
    ea = np.unwrap(np.nan_to_num(e), axis=0)
    ea += 2 * np.pi * np.round((ed[:1] - ea[:1]) / (2 * np.pi))
    return _desired_vs_actual(t, ed, ea, [f"{n} [rad]" for n in ZYX_NAMES],
                              "Fig. 6b: end-effector orientation, ZYX angles\n" + _title(log),
                              out / "fig6_ee_orientation.png")


def fig7_tracking_errors(log: FlightLog, out: Path) -> Path | None:
    t, xd, p, e = _ee_pairs(log)
    if not t.size:
        return None
    pos = np.linalg.norm(xd[:, :3] - p, axis=1)
    rot = np.linalg.norm(wrap_angle(xd[:, 3:] - e), axis=1)
    t_div = _diverged_at(log)
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True)
    for ax, y, unit, name in ((axes[0], pos, "m", r"$\|p_{e,d} - p_e\|$"),
                              (axes[1], rot, "rad", r"$\|\phi_{e,d} - \phi_e\|$")):
        ax.plot(t, y, color=_COLORS[0], lw=1.0, label=name)
        ax.axhline(4e-2, color="gray", ls="--", lw=1.0,
                   label=f"paper Fig. 7 transient peak ~4e-2 {unit}")
        _mark_divergence(ax, t_div)
        ax.set_ylabel(f"error norm [{unit}]")
        _time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_xlabel("")
    axes[0].set_title("Fig. 7: end-effector tracking errors (ground truth)\n" + _title(log),
                      fontsize=10)
    return _finish(fig, out / "fig7_tracking_errors.png")


def fig5_clik_errors(log: FlightLog, out: Path) -> Path | None:
    _tn, t, err = _series(log, T.INTERNALS, "clik_error", 6)
    if not t.size:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True)
    for ax, y, unit, name, paper in (
            (axes[0], np.linalg.norm(err[:, :3], axis=1), "m", "position", 3e-3),
            (axes[1], np.linalg.norm(err[:, 3:], axis=1), "rad", "orientation", 9e-3)):
        ax.plot(t, y, color=_COLORS[0], lw=1.0, label=f"CLIK {name} error norm")
        ax.axhline(paper, color="gray", ls="--", lw=1.0,
                   label=f"paper Fig. 5 peak ~{paper:.0e} {unit}")
        ax.set_ylabel(f"{name} error norm [{unit}]")
        _time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    axes[0].set_xlabel("")
    axes[0].set_title(r"Fig. 5: CLIK error norms, $e = x_{e,d} - x_{e,r}$" + "\n"
                      + _title(log), fontsize=10)
    return _finish(fig, out / "fig5_clik_errors.png")


def _saturated_spans(t: np.ndarray, f: np.ndarray, f_min: float, f_max: float,
                     dt: float) -> list[list[tuple[float, float]]]:
    """Per rotor, the time spans [(t_start, t_end), ...] its command is saturated
    (`recompute.saturated`): runs of consecutive saturated ticks, each tick lasting until
    the next one (the last one dt), so the spans' lengths add up to the time saturated."""
    if not t.size:
        return [[] for _ in range(f.shape[1] if f.ndim == 2 else 4)]
    ends = np.append(t[1:], t[-1] + dt)
    sat = saturated(f, f_min, f_max)
    spans = []
    for i in range(sat.shape[1]):
        edges = np.diff(np.concatenate([[0], sat[:, i].astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
        spans.append([(float(t[a]), float(ends[b])) for a, b in zip(starts, stops)])
    return spans


def fig8_rotor_thrusts(log: FlightLog, out: Path) -> Path | None:
    _tn, t, f = _series(log, T.COMMANDS, "rotor_thrust_n", 4)
    if not t.size:
        return None
    limits = rotor_limits(log.config)
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    for i in range(4):
        ax.plot(t, f[:, i], lw=0.8, color=_COLORS[i], label=f"rotor {i + 1}")
    ax.axhline(0.0, color="black", lw=0.6)
    if limits is None:
        what = "negative thrust allowed"
    else:
        f_min, f_max = limits
        lo, hi = ax.get_ylim()         # the thrusts' own range: a far limit is not drawn
        span = hi - lo
        for value, name in ((f_min, "min"), (f_max, "max")):
            if abs(value) < NO_LIMIT_N and lo - span <= value <= hi + span:
                ax.axhline(value, color="dimgray", ls="--", lw=1.0,
                           label=fr"$f_{{\mathrm{{{name}}}}}$ = {value:g} N")
        for i, spans in enumerate(_saturated_spans(t, f, f_min, f_max, _tick_dt(log))):
            for j, (a, b) in enumerate(spans):
                ax.axvspan(a, b, color=_COLORS[i], alpha=0.15, lw=0,
                           label=f"rotor {i + 1} saturated" if j == 0 else None)
        what = (f"limits {f_min:g} to {f_max:g} N, saturated spans shaded"
                if abs(f_min) < NO_LIMIT_N and abs(f_max) < NO_LIMIT_N else
                f"limit {f_min if abs(f_min) < NO_LIMIT_N else f_max:g} N, "
                "saturated spans shaded")
    _mark_divergence(ax, _diverged_at(log))
    ax.set_ylabel("rotor thrust [N]")
    _time_axes(ax, t)
    ax.legend(loc="best", fontsize=8, ncol=2)
    ax.set_title(f"Fig. 8: rotor thrusts (applied commands; {what})\n"
                 + _title(log), fontsize=10)
    return _finish(fig, out / "fig8_rotor_thrusts.png")


def fig9_joint_torques(log: FlightLog, out: Path) -> Path | None:
    _tn, t, tau = _series(log, T.COMMANDS, "joint_torque_nm", 5)
    if not t.size:
        return None
    # linear, one panel per joint with its own scale: joints 4-5 are one to three orders
    # of magnitude below joints 1-3
    fig, axes = plt.subplots(5, 1, figsize=(8.0, 10.0), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, tau[:, j], lw=0.7, color=_COLORS[j],
                label=fr"$\tau_{j + 1}$ (max $|\tau|$ {np.nanmax(np.abs(tau[:, j])):.1e} N m)"
                if np.isfinite(tau[:, j]).any() else fr"$\tau_{j + 1}$")
        ax.axhline(0.0, color="black", lw=0.5)
        ax.set_ylabel(f"joint {j + 1} [N m]")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        _time_axes(ax, t)
        ax.legend(loc="upper left", fontsize=8)
        if j < 4:
            ax.set_xlabel("")
    axes[0].set_title("Fig. 9: joint torques (applied commands, linear scale, one panel "
                      "per joint)\n" + _title(log), fontsize=10)
    return _finish(fig, out / "fig9_joint_torques.png")


def fig10_inertia_norm(log: FlightLog, out: Path) -> Path | None:
    rows = _rows(log, T.INTERNALS, "M_norm", "M0_norm")
    if not rows:
        return None
    t = np.array([d.get("t_s", tn * 1e-9) for tn, d in rows], dtype=float)
    m = _vec([d["M_norm"] for _t, d in rows], 1)[:, 0]
    m0 = _vec([d["M0_norm"] for _t, d in rows], 1)[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(m - m0) / np.abs(m)
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True,
                             gridspec_kw={"height_ratios": [2, 1]})
    axes[0].plot(t, m, color=_COLORS[0], lw=1.5, label=r"$\|M(\xi)\|$")
    axes[0].plot(t, m0, "--", color=_COLORS[1], lw=1.5,
                 label=r"$\|M_0(\xi)\|$ (2nd, 3rd columns of $M_{p\phi}$ zeroed)")
    axes[0].set_ylabel("Frobenius norm [mixed units]")
    axes[1].plot(t, rel, color=_COLORS[2], lw=1.0,
                 label=r"$|\,\|M\| - \|M_0\|\,| \,/\, \|M\|$")
    axes[1].set_ylabel("relative difference [-]")
    axes[1].ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    for ax in axes:
        _time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_xlabel("")
    axes[0].set_title("Fig. 10: norm of the controller's inertia matrix\n" + _title(log),
                      fontsize=10)
    return _finish(fig, out / "fig10_inertia_norm.png")


# -- the wire ---------------------------------------------------------------------------
def _tick_dt(log: FlightLog) -> float:
    try:
        return 1.0 / float(log.config["conditions"]["control_rate_hz"])
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return 0.004


def _bins(log: FlightLog, dt: float) -> np.ndarray:
    """1 s bins of log time from 0 to the end of the last logged tick (a tail shorter than
    half a second joins the bin before it, so the last rate is not a spike or a dip)."""
    per_tick = [rows[-1][0] for topic in (T.TRUTH, T.COMMANDS)
                if (rows := log.topic(topic))]
    ends = per_tick or [rows[-1][0] for rows in log.messages.values() if rows]
    t_end = (max(ends) * 1e-9 if ends else 0.0) + dt
    edges = np.arange(0.0, t_end, 1.0)
    if edges.size == 0:
        return np.array([0.0, t_end])
    if t_end - edges[-1] < 0.5 and edges.size > 1:
        edges[-1] = t_end
    else:
        edges = np.append(edges, t_end)
    return edges


def _rate(times_s: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Messages per second in each bin; messages after the last tick (the end-of-run
    frames) count in the last bin."""
    counts, _ = np.histogram(np.clip(times_s, edges[0], edges[-1]), bins=edges)
    return counts / np.diff(edges)


def wire_health(log: FlightLog, out: Path) -> Path | None:
    if not any(log.topic(t) for t in T.WIRE_TRAFFIC):
        return None
    dt = _tick_dt(log)
    edges = _bins(log, dt)
    events = _rows(log, T.WIRE_EVENTS, "event")
    fig, axes = plt.subplots(2, 2, figsize=(12.0, 8.0))
    (ax_mav, ax_can), (ax_tick, ax_src) = axes

    def mark_events(ax) -> None:
        seen = set()
        for t_ns, ev in events:
            kind = str(ev["event"])
            color = "red" if kind == "failsafe" else "orange"
            ax.axvline(t_ns * 1e-9, color=color, lw=0.8, alpha=0.7,
                       ls="-" if kind == "failsafe" else ":",
                       label=None if kind in seen else f"event: {kind}")
            seen.add(kind)

    def streams(topics, ax, prefix: bool) -> None:
        i = 0
        for topic in topics:
            by_name: dict[str, list[float]] = {}
            for t_ns, d in log.topic(topic):
                name = d.get("name") if isinstance(d, dict) else None
                by_name.setdefault(name or "undecoded", []).append(t_ns * 1e-9)
            short = {T.MAVLINK_SIM_TO_CONTROLLER: "sim->ctl",
                     T.MAVLINK_CONTROLLER_TO_SIM: "ctl->sim"}.get(topic, topic)
            for name, ts in sorted(by_name.items()):
                label = f"{short}: {name}" if prefix else name
                # coincident rates (e.g. ATTITUDE and LOCAL_POSITION_NED, both 25/s)
                # show as nested lines: the first drawn is the widest
                ax.stairs(_rate(np.array(ts), edges), edges,
                          color=_COLORS[i % len(_COLORS)], lw=max(3.5 - 0.5 * i, 0.8),
                          baseline=None, ls="-" if i < len(_COLORS) else "--",
                          label=label)
                i += 1
        if i == 0:
            ax.text(0.5, 0.5, "no messages logged", ha="center", va="center",
                    transform=ax.transAxes)
        if i:
            ax.set_yscale("log")
            lo, hi = ax.get_ylim()
            ax.set_ylim(min(lo, 0.5), hi * 60.0)      # room for the legend above
        ax.set_xlabel("log (sim) time [s]")
        ax.set_ylabel("messages per second [1/s]")
        ax.grid(True, which="both", alpha=0.3)
        mark_events(ax)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper center", fontsize=7, ncol=2 if prefix else 3)

    streams(T.MAVLINK, ax_mav, True)
    ax_mav.set_title("MAVLink message rates per stream (1 s bins)", fontsize=10)
    streams((T.CAN_JOINT_BUS,), ax_can, False)
    ax_can.set_title("CAN joint-bus frame rates per frame (1 s bins)", fontsize=10)

    # per-tick counts: every tick the ground truth was logged for, zero included
    ticks = sorted({t for t, _d in log.topic(T.TRUTH)})
    width = 0.4
    for j, (topic, label) in enumerate(((T.CAN_JOINT_BUS, "CAN frames"),
                                        (T.MAVLINK_CONTROLLER_TO_SIM,
                                         "MAVLink controller->sim"))):
        per_tick = Counter(t for t, _d in log.topic(topic))
        counts = Counter(per_tick.get(t, 0) for t in ticks) if ticks else Counter(
            per_tick.values())
        if counts:
            ks = np.array(sorted(counts))
            ax_tick.bar(ks + (j - 0.5) * width, [counts[k] for k in ks], width=width,
                        color=_COLORS[j], label=label)
    ax_tick.set_yscale("log")
    ax_tick.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax_tick.set_xlabel("messages logged at one tick [-]")
    ax_tick.set_ylabel("number of ticks [-]")
    ax_tick.set_title(f"Messages per control tick ({len(ticks)} ticks)", fontsize=10)
    ax_tick.grid(True, axis="y", which="both", alpha=0.3)
    if ax_tick.get_legend_handles_labels()[0]:
        ax_tick.legend(loc="best", fontsize=8)

    sources: dict[str, list[float]] = {}
    top = 0.0
    for t_ns, d in _rows(log, T.COMMANDS, "source"):
        sources.setdefault(str(d["source"]), []).append(t_ns * 1e-9)
    for i, (src, ts) in enumerate(sorted(sources.items())):
        rate = _rate(np.array(ts), edges)
        top = max(top, float(rate.max(initial=0.0)))
        ax_src.stairs(rate, edges, lw=1.2, baseline=None,
              color={"controller": _COLORS[0], "held": _COLORS[1],
                     "failsafe": "red"}.get(src, _COLORS[(i + 3) % len(_COLORS)]),
              label=f"{src} ({len(ts)} ticks)")
    mark_events(ax_src)
    ax_src.set_xlabel("log (sim) time [s]")
    ax_src.set_ylabel("applied commands per second [1/s]")
    ax_src.set_title("Applied commands by source (1 s bins)", fontsize=10)
    ax_src.grid(True, alpha=0.3)
    ax_src.set_ylim(0.0, 1.15 * top if top > 0 else 1.0)
    if ax_src.get_legend_handles_labels()[0]:
        ax_src.legend(loc="lower left", fontsize=8)
    for ax in (ax_mav, ax_can, ax_src):
        if edges.size > 1:
            ax.set_xlim(edges[0], edges[-1])
    n_ev = Counter(str(ev["event"]) for _t, ev in events)
    ev_text = ", ".join(f"{n} {k}" for k, n in sorted(n_ev.items())) or "no wire events"
    fig.suptitle(f"Wire health: {_title(log)}; {ev_text}", fontsize=11)
    return _finish(fig, out / "wire_health.png")


FIGURES = (fig4_path3d, fig5_clik_errors, fig6_ee_position, fig6_ee_orientation,
           fig7_tracking_errors, fig8_rotor_thrusts, fig9_joint_torques, fig10_inertia_norm,
           wire_health)


def internals_names(log: FlightLog) -> dict[str, int | None]:
    """The controller's internals the log holds: name -> size (None for one float), in
    the order of their first appearance."""
    names: dict[str, int | None] = {}
    for _t, d in log.topic(T.INTERNALS):
        if isinstance(d, dict):
            for k, v in d.items():
                if k != "t_s" and k not in names:
                    names[k] = len(v) if isinstance(v, list) else None
    return names


def plot_internals(log: FlightLog, names: list[str], out_dir: Path) -> list[Path]:
    """One figure a name: the internal's values (each component of an array) over time,
    `internals_NAME.png`."""
    out = []
    for name in names:
        _tn, t, v = _series(log, T.INTERNALS, name)
        v = v.reshape(len(t), -1)
        fig, ax = plt.subplots(figsize=(8.0, 4.0))
        for j in range(v.shape[1]):
            ax.plot(t, v[:, j], lw=0.8, color=_COLORS[j % len(_COLORS)],
                    label=name if v.shape[1] == 1 else f"{name}[{j}]")
        _time_axes(ax, t)
        ax.legend(loc="best", fontsize=8, ncol=2)
        ax.set_title(f"the controller's `{name}` (internals)\n" + _title(log), fontsize=10)
        out.append(_finish(fig, Path(out_dir) / f"internals_{name}.png"))
    return out


def write_plots(log: FlightLog, out_dir: Path) -> list[Path]:
    """Write the figures the log has data for into out_dir; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for figure in FIGURES:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)   # all-NaN slices and the like
                path = figure(log, out)
        except Exception as exc:          # one bad figure must not cost the others
            plt.close("all")
            warnings.warn(f"{figure.__name__}: not drawn ({type(exc).__name__}: {exc})",
                          stacklevel=2)
            continue
        if path is not None:
            written.append(path)
    return written
