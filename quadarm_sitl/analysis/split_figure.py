"""The figure of where the EE error comes from (quadarm_sitl.analysis.error_split)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadarm_sitl.analysis.error_split import ee_error_split
from quadarm_sitl.analysis.figure_kit import (COLORS, diverged_at, finish, mark_divergence,
                                              plt, time_axes, title)
from quadarm_sitl.flightlog.reader import FlightLog


def ee_error_split_figure(log: FlightLog, out: Path) -> Path | None:
    split = ee_error_split(log)
    if split is None:
        return None
    t = split.t_s
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True)
    panels = ((axes[0], "m", (np.linalg.norm(split.pos_total_m, axis=1),
                              np.linalg.norm(split.pos_vehicle_m, axis=1),
                              np.linalg.norm(split.pos_arm_m, axis=1))),
              (axes[1], "rad", (split.rot_total_rad, split.rot_vehicle_rad,
                                split.rot_arm_rad)))
    names = ("EE error", "the vehicle's pose error's part", "the arm's part")
    for ax, unit, curves in panels:
        for k, (y, name) in enumerate(zip(curves, names)):
            ax.plot(t, y, color=COLORS[k], lw=1.3 if k == 0 else 1.0, label=name)
        mark_divergence(ax, diverged_at(log))
        ax.set_ylabel(f"{'position' if unit == 'm' else 'rotation'} [{unit}]")
        time_axes(ax, t)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_xlabel("")
    axes[0].set_title("Where the EE error comes from: the vehicle's pose error and the arm's\n"
                      + title(log), fontsize=10)
    return finish(fig, out / "ee_error_split.png")
