"""The wire figure of a flight, from its log: what crossed the wire, tick by tick (rates,
re-sends, faults, the failsafe); drawn only for logs with MAVLink or CAN traffic."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
from matplotlib.ticker import MaxNLocator

from quadarm_sitl.analysis.figure_kit import COLORS, finish, plt, rows_with, tick_dt, title
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog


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
    dt = tick_dt(log)
    edges = _bins(log, dt)
    events = rows_with(log, T.WIRE_EVENTS, "event")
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
                          color=COLORS[i % len(COLORS)], lw=max(3.5 - 0.5 * i, 0.8),
                          baseline=None, ls="-" if i < len(COLORS) else "--",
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
                        color=COLORS[j], label=label)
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
    for t_ns, d in rows_with(log, T.COMMANDS, "source"):
        sources.setdefault(str(d["source"]), []).append(t_ns * 1e-9)
    for i, (src, ts) in enumerate(sorted(sources.items())):
        rate = _rate(np.array(ts), edges)
        top = max(top, float(rate.max(initial=0.0)))
        ax_src.stairs(rate, edges, lw=1.2, baseline=None,
              color={"controller": COLORS[0], "held": COLORS[1],
                     "failsafe": "red"}.get(src, COLORS[(i + 3) % len(COLORS)]),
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
    fig.suptitle(f"Wire health: {title(log)}; {ev_text}", fontsize=11)
    return finish(fig, out / "wire_health.png")
