"""The figure of what the world did (scenarios with a world, topic /world/state), beside
the EE errors on the same time axis: the wind at the vehicle (world x, y, z and its speed),
the contact force and the pushes (magnitudes, N), the payload held (kg), and the EE
position and orientation errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadarm_iface.frames import wrap_angle

from quadarm_sitl.analysis.figure_kit import (COLORS, diverged_at, ee_pairs, finish,
                                              mark_divergence, plt, rows_with, time_axes, title)
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog


def world_figure(log: FlightLog, out: Path) -> Path | None:
    rows = rows_with(log, T.WORLD, "wind_world_m_s")
    if not rows:
        return None
    t = np.array([d["t_s"] for _t, d in rows])
    col = lambda key: np.array([d[key] for _t, d in rows], float)          # noqa: E731
    wind = col("wind_world_m_s")
    contact = np.linalg.norm(col("contact_force_world_n"), axis=1)
    push = np.maximum(np.linalg.norm(col("push_vehicle_world")[:, :3], axis=1),
                      np.linalg.norm(col("push_ee_world")[:, :3], axis=1))
    payload = col("payload_mass_kg")
    t_e, xd, p, e = ee_pairs(log)
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 9.0), sharex=True)
    for k, name in enumerate("xyz"):
        axes[0].plot(t, wind[:, k], color=COLORS[k], lw=1.0, label=f"wind {name}")
    axes[0].plot(t, np.linalg.norm(wind, axis=1), color="k", lw=1.2, label="speed")
    axes[0].set_ylabel("wind (world) [m/s]")
    axes[1].plot(t, contact, color=COLORS[0], lw=1.2, label="contact force")
    axes[1].plot(t, push, color=COLORS[1], lw=1.0, label="push")
    axes[1].set_ylabel("force [N]")
    ax_m = axes[1].twinx()
    ax_m.step(t, payload, where="post", color=COLORS[2], lw=1.0, label="payload held")
    ax_m.set_ylabel("payload [kg]")
    axes[2].plot(t_e, np.linalg.norm(xd[:, :3] - p, axis=1), color=COLORS[0], lw=1.2)
    axes[2].set_ylabel("EE position error [m]")
    axes[3].plot(t_e, np.linalg.norm(wrap_angle(xd[:, 3:] - e), axis=1), color=COLORS[1],
                 lw=1.2)
    axes[3].set_ylabel("EE orientation error [rad]")
    for ax in axes:
        mark_divergence(ax, diverged_at(log))
        time_axes(ax, t)
    axes[0].legend(loc="best", fontsize=8, ncol=4)
    lines = axes[1].get_legend_handles_labels()
    extra = ax_m.get_legend_handles_labels()
    axes[1].legend(lines[0] + extra[0], lines[1] + extra[1], loc="best", fontsize=8)
    for ax in axes[:-1]:
        ax.set_xlabel("")
    axes[0].set_title("What the world did, beside the EE errors\n" + title(log), fontsize=10)
    return finish(fig, out / "world.png")
