"""The figure of what the world did (scenarios with a world, topic /world/state), beside
the EE errors on the same time axis: a panel for each part of the world that acted in the
flight (the wind at the vehicle, world x, y, z and its speed; the contact force and the
pushes, magnitudes in N; the payload held, kg), none for a part that did not (a flight in
still air has no wind panel), then the EE position and orientation errors. No figure when
no part of the world acted."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadarm_iface.frames import wrap_angle

from quadarm_sitl.analysis.figure_kit import (COLORS, diverged_at, ee_pairs, finish,
                                              mark_divergence, plt, rows_with, time_axes, title)
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog

PANEL_HEIGHT_IN = 2.2


def world_figure(log: FlightLog, out: Path) -> Path | None:
    rows = rows_with(log, T.WORLD, "wind_world_m_s")
    if not rows:
        return None
    t = np.array([d["t_s"] for _t, d in rows])
    col = lambda key: np.array([d[key] for _t, d in rows], float)          # noqa: E731
    wind = col("wind_world_m_s")
    forces = {"contact force": np.linalg.norm(col("contact_force_world_n"), axis=1),
              "push": np.maximum(np.linalg.norm(col("push_vehicle_world")[:, :3], axis=1),
                                 np.linalg.norm(col("push_ee_world")[:, :3], axis=1))}
    forces = {name: f for name, f in forces.items() if np.any(f != 0.0)}
    payload = col("payload_mass_kg")
    world_panels = []                  # a panel drawer for each part that acted
    if np.any(wind != 0.0):
        world_panels.append(lambda ax: _wind(ax, t, wind))
    if forces:
        world_panels.append(lambda ax: _forces(ax, t, forces))
    if np.any(payload != 0.0):
        world_panels.append(lambda ax: _payload(ax, t, payload))
    if not world_panels:
        return None
    t_e, xd, p, e = ee_pairs(log)
    n = len(world_panels) + 2
    fig, axes = plt.subplots(n, 1, figsize=(8.0, PANEL_HEIGHT_IN * n), sharex=True)
    for ax, draw in zip(axes, world_panels):
        draw(ax)
    axes[-2].plot(t_e, np.linalg.norm(xd[:, :3] - p, axis=1), color=COLORS[0], lw=1.2)
    axes[-2].set_ylabel("EE position error [m]")
    axes[-1].plot(t_e, np.linalg.norm(wrap_angle(xd[:, 3:] - e), axis=1), color=COLORS[1],
                  lw=1.2)
    axes[-1].set_ylabel("EE orientation error [rad]")
    for ax in axes:
        mark_divergence(ax, diverged_at(log))
        time_axes(ax, t)
    for ax in axes[:-1]:
        ax.set_xlabel("")
    axes[0].set_title("What the world did, beside the EE errors\n" + title(log), fontsize=10)
    return finish(fig, out / "world.png")


def _wind(ax, t, wind) -> None:
    for k, name in enumerate("xyz"):
        ax.plot(t, wind[:, k], color=COLORS[k], lw=1.0, label=f"wind {name}")
    ax.plot(t, np.linalg.norm(wind, axis=1), color="k", lw=1.2, label="speed")
    ax.set_ylabel("wind (world) [m/s]")
    ax.legend(loc="best", fontsize=8, ncol=4)


def _forces(ax, t, forces: dict) -> None:
    for k, (name, f) in enumerate(forces.items()):
        ax.plot(t, f, color=COLORS[k], lw=1.2, label=name)
    ax.set_ylabel("force [N]")
    ax.legend(loc="best", fontsize=8)


def _payload(ax, t, payload) -> None:
    ax.step(t, payload, where="post", color=COLORS[2], lw=1.0, label="payload held")
    ax.set_ylabel("payload [kg]")
    ax.legend(loc="best", fontsize=8)
