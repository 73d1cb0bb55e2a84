"""The controller's internals in a flight's log: which it holds, and a figure of each."""

from __future__ import annotations

from pathlib import Path

from quadarm_sitl.analysis.figure_kit import COLORS, finish, plt, series, time_axes, title
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog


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
        _tn, t, v = series(log, T.INTERNALS, name)
        v = v.reshape(len(t), -1)
        fig, ax = plt.subplots(figsize=(8.0, 4.0))
        for j in range(v.shape[1]):
            ax.plot(t, v[:, j], lw=0.8, color=COLORS[j % len(COLORS)],
                    label=name if v.shape[1] == 1 else f"{name}[{j}]")
        time_axes(ax, t)
        ax.legend(loc="best", fontsize=8, ncol=2)
        ax.set_title(f"the controller's `{name}` (internals)\n" + title(log), fontsize=10)
        out.append(finish(fig, Path(out_dir) / f"internals_{name}.png"))
    return out
