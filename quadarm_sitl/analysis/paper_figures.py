"""The paper's figures (Figs. 4-10) of a flight, from its log: the EE path, the CLIK and
tracking errors, the EE pose desired and actual, the rotor thrusts with their limits, the
joint torques, the inertia norm. The paper's own peaks (Figs. 5 and 7) are drawn beside a
flight of the paper's task only: on another scenario they measure nothing.

Conventions (those of the metrics, `quadarm_sitl.flight.metrics`): time is the sim time
`t_s` carried by each message; the EE orientation is the ZYX angles [psi, theta, phi]
(yaw, pitch, roll); the orientation error is the norm of the wrapped difference of the
ZYX angles (paper Fig. 7b).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.ticker import MaxNLocator

from quadarm_iface.frames import wrap_angle
from quadarm_sim.rotors import saturated_between as saturated

from quadarm_sitl.analysis.figure_kit import (COLORS, XYZ_NAMES, ZYX_NAMES, diverged_at,
                                              ee_pairs, finish, mark_divergence, plt, rows_with,
                                              series, tick_dt, time_axes, title, vec)
from quadarm_sitl.analysis.recompute import NO_LIMIT_N, rotor_limits
from quadarm_sitl.analysis.report import PAPER_EE_PEAK, paper_value
from quadarm_sitl.flight.summary import flew_paper_task
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog

# Fig. 4's 3-D box: an axis is drawn at least this share of the longest one (a flat path
# keeps room for its tick labels), with at most this many tick intervals, its name this
# many points off the tick labels, the box at this share of the axes (the names at its
# edges stay on the figure)
PATH3D_MIN_BOX_SHARE = 0.25
PATH3D_TICK_BINS = 4
PATH3D_LABEL_PAD = 18
PATH3D_ZOOM = 0.85


def fig4_path3d(log: FlightLog, out: Path) -> Path | None:
    t, xd, p, _e = ee_pairs(log)
    if not t.size:
        return None
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)
    fig = plt.figure(figsize=(8.0, 7.0))
    ax = fig.add_subplot(projection="3d")
    ax.plot(xd[:, 0], xd[:, 1], xd[:, 2], "--", color=COLORS[0], lw=1.5, label="desired")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "-", color=COLORS[1], lw=1.0, label="actual")
    ax.scatter(*p[0], color="green", s=25, label="start")
    ax.scatter(*p[-1], color="black", marker="x", s=30, label=f"end (t = {t[-1]:.2f} s)")
    both = np.vstack([xd[:, :3], p])
    span = np.nanmax(both, axis=0) - np.nanmin(both, axis=0)
    if np.all(np.isfinite(span)):
        ax.set_box_aspect(tuple(np.maximum(span, PATH3D_MIN_BOX_SHARE
                                           * max(float(span.max()), 1e-3))),
                          zoom=PATH3D_ZOOM)
    for axis, name in zip((ax.xaxis, ax.yaxis, ax.zaxis), XYZ_NAMES):
        axis.set_major_locator(MaxNLocator(nbins=PATH3D_TICK_BINS))
        axis.set_label_text(f"{name} [m]")
        axis.labelpad = PATH3D_LABEL_PAD
    ax.set_title("Fig. 4: end-effector path, desired vs actual\n" + title(log), fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    return finish(fig, out / "fig4_path3d.png")


def _desired_vs_actual(t, desired, actual, ylabels, title: str, path: Path) -> Path:
    """One panel per component: desired dashed, actual solid (Fig. 6 of the paper)."""
    fig, axes = plt.subplots(len(ylabels), 1, figsize=(8.0, 7.0), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, desired[:, i], "--", color=COLORS[0], lw=1.5, label="desired")
        ax.plot(t, actual[:, i], "-", color=COLORS[1], lw=1.0, label="actual")
        ax.set_ylabel(ylabels[i])
        time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
    for ax in axes[:-1]:
        ax.set_xlabel("")
    axes[0].set_title(title, fontsize=10)
    return finish(fig, path)


def fig6_ee_position(log: FlightLog, out: Path) -> Path | None:
    t, xd, p, _e = ee_pairs(log)
    if not t.size:
        return None
    ylabels = [f"$p_{{e,{n}}}$ [m]" for n in XYZ_NAMES]
    return _desired_vs_actual(t, xd[:, :3], p, ylabels,
                              "Fig. 6a: end-effector position, world frame\n" + title(log),
                              out / "fig6_ee_position.png")


def fig6_ee_orientation(log: FlightLog, out: Path) -> Path | None:
    t, xd, _p, e = ee_pairs(log)
    if not t.size:
        return None
    # unwrapped for display (a yaw near +-pi would otherwise jump by 2 pi)
    ed = np.unwrap(np.nan_to_num(xd[:, 3:]), axis=0)
    ea = np.unwrap(np.nan_to_num(e), axis=0)
    ea += 2 * np.pi * np.round((ed[:1] - ea[:1]) / (2 * np.pi))
    return _desired_vs_actual(t, ed, ea, [f"{n} [rad]" for n in ZYX_NAMES],
                              "Fig. 6b: end-effector orientation, ZYX angles\n" + title(log),
                              out / "fig6_ee_orientation.png")


def fig7_tracking_errors(log: FlightLog, out: Path) -> Path | None:
    t, xd, p, e = ee_pairs(log)
    if not t.size:
        return None
    pos = np.linalg.norm(xd[:, :3] - p, axis=1)
    rot = np.linalg.norm(wrap_angle(xd[:, 3:] - e), axis=1)
    t_div = diverged_at(log)
    paper = paper_value(PAPER_EE_PEAK)
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True)
    for ax, y, unit, name in ((axes[0], pos, "m", r"$\|p_{e,d} - p_e\|$"),
                              (axes[1], rot, "rad", r"$\|\phi_{e,d} - \phi_e\|$")):
        ax.plot(t, y, color=COLORS[0], lw=1.0, label=name)
        if flew_paper_task(log.config):
            ax.axhline(PAPER_EE_PEAK, color="gray", ls="--", lw=1.0,
                       label=f"paper Fig. 7 transient peak ~{paper} {unit}")
        mark_divergence(ax, t_div)
        ax.set_ylabel(f"error norm [{unit}]")
        time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_xlabel("")
    axes[0].set_title("Fig. 7: end-effector tracking errors (ground truth)\n" + title(log),
                      fontsize=10)
    return finish(fig, out / "fig7_tracking_errors.png")


def fig5_clik_errors(log: FlightLog, out: Path) -> Path | None:
    _tn, t, err = series(log, T.INTERNALS, "clik_error", 6)
    if not t.size:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True)
    for ax, y, unit, name, paper in (
            (axes[0], np.linalg.norm(err[:, :3], axis=1), "m", "position", 3e-3),
            (axes[1], np.linalg.norm(err[:, 3:], axis=1), "rad", "orientation", 9e-3)):
        ax.plot(t, y, color=COLORS[0], lw=1.0, label=f"CLIK {name} error norm")
        if flew_paper_task(log.config):
            ax.axhline(paper, color="gray", ls="--", lw=1.0,
                       label=f"paper Fig. 5 peak ~{paper_value(paper)} {unit}")
        ax.set_ylabel(f"{name} error norm [{unit}]")
        time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    axes[0].set_xlabel("")
    axes[0].set_title(r"Fig. 5: CLIK error norms, $e = x_{e,d} - x_{e,r}$" + "\n"
                      + title(log), fontsize=10)
    return finish(fig, out / "fig5_clik_errors.png")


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
    _tn, t, f = series(log, T.COMMANDS, "rotor_thrust_n", 4)
    if not t.size:
        return None
    limits = rotor_limits(log.config)
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    for i in range(4):
        ax.plot(t, f[:, i], lw=0.8, color=COLORS[i], label=f"rotor {i + 1}")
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
        for i, spans in enumerate(_saturated_spans(t, f, f_min, f_max, tick_dt(log))):
            for j, (a, b) in enumerate(spans):
                ax.axvspan(a, b, color=COLORS[i], alpha=0.15, lw=0,
                           label=f"rotor {i + 1} saturated" if j == 0 else None)
        what = (f"limits {f_min:g} to {f_max:g} N, saturated spans shaded"
                if abs(f_min) < NO_LIMIT_N and abs(f_max) < NO_LIMIT_N else
                f"limit {f_min if abs(f_min) < NO_LIMIT_N else f_max:g} N, "
                "saturated spans shaded")
    mark_divergence(ax, diverged_at(log))
    ax.set_ylabel("rotor thrust [N]")
    time_axes(ax, t)
    ax.legend(loc="best", fontsize=8, ncol=2)
    ax.set_title(f"Fig. 8: rotor thrusts (applied commands; {what})\n"
                 + title(log), fontsize=10)
    return finish(fig, out / "fig8_rotor_thrusts.png")


def fig9_joint_torques(log: FlightLog, out: Path) -> Path | None:
    _tn, t, tau = series(log, T.COMMANDS, "joint_torque_nm", 5)
    if not t.size:
        return None
    # linear, one panel per joint with its own scale: joints 4-5 are one to three orders
    # of magnitude below joints 1-3
    fig, axes = plt.subplots(5, 1, figsize=(8.0, 10.0), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, tau[:, j], lw=0.7, color=COLORS[j],
                label=fr"$\tau_{j + 1}$ (max $|\tau|$ {np.nanmax(np.abs(tau[:, j])):.1e} N m)"
                if np.isfinite(tau[:, j]).any() else fr"$\tau_{j + 1}$")
        ax.axhline(0.0, color="black", lw=0.5)
        ax.set_ylabel(f"joint {j + 1} [N m]")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        time_axes(ax, t)
        ax.legend(loc="upper left", fontsize=8)
        if j < 4:
            ax.set_xlabel("")
    axes[0].set_title("Fig. 9: joint torques (applied commands, linear scale, one panel "
                      "per joint)\n" + title(log), fontsize=10)
    return finish(fig, out / "fig9_joint_torques.png")


def fig10_inertia_norm(log: FlightLog, out: Path) -> Path | None:
    found = rows_with(log, T.INTERNALS, "M_norm", "M0_norm")
    if not found:
        return None
    t = np.array([d.get("t_s", tn * 1e-9) for tn, d in found], dtype=float)
    m = vec([d["M_norm"] for _t, d in found], 1)[:, 0]
    m0 = vec([d["M0_norm"] for _t, d in found], 1)[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(m - m0) / np.abs(m)
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True,
                             gridspec_kw={"height_ratios": [2, 1]})
    axes[0].plot(t, m, color=COLORS[0], lw=1.5, label=r"$\|M(\xi)\|$")
    axes[0].plot(t, m0, "--", color=COLORS[1], lw=1.5,
                 label=r"$\|M_0(\xi)\|$ (2nd, 3rd columns of $M_{p\phi}$ zeroed)")
    axes[0].set_ylabel("Frobenius norm [mixed units]")
    axes[1].plot(t, rel, color=COLORS[2], lw=1.0,
                 label=r"$|\,\|M\| - \|M_0\|\,| \,/\, \|M\|$")
    axes[1].set_ylabel("relative difference [-]")
    axes[1].ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    for ax in axes:
        time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_xlabel("")
    axes[0].set_title("Fig. 10: norm of the controller's inertia matrix\n" + title(log),
                      fontsize=10)
    return finish(fig, out / "fig10_inertia_norm.png")
