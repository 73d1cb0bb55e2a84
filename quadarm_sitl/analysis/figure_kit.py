"""What the figures of a flight share: the log read into arrays (non-finite values as NaN),
the EE pose pairs, the title, the time axis, saving (quadarm_sitl.analysis.plots)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from quadarm_iface.frames import zyx_from_rotation  # noqa: E402

from quadarm_sitl.config import shipped_control_rate_hz  # noqa: E402
from quadarm_sitl.flight.summary import flown_by  # noqa: E402
from quadarm_sitl.flightlog import topics as T  # noqa: E402
from quadarm_sitl.flightlog.reader import FlightLog  # noqa: E402

DPI = 110
ZYX_NAMES = (r"yaw $\psi_e$", r"pitch $\theta_e$", r"roll $\phi_e$")
XYZ_NAMES = ("x", "y", "z")
COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


# -- reading the log into arrays ----------------------------------------------------
def rows_with(log: FlightLog, topic: str, *keys: str) -> list[tuple[int, dict]]:
    """The topic's rows that carry every key (a dict; skips anything else)."""
    return [(t, d) for t, d in log.topic(topic)
            if isinstance(d, dict) and all(k in d for k in keys)]


def vec(values, width: int | None = None) -> np.ndarray:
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


def series(log: FlightLog, topic: str, key: str, width: int | None = None):
    """(log_time_ns, t_s, values (n, width)) of one field of a JSON topic."""
    found = rows_with(log, topic, key)
    t_ns = np.array([t for t, _d in found], dtype=np.int64)
    t_s = np.array([d.get("t_s", t * 1e-9) for t, d in found], dtype=float)
    return t_ns, t_s, vec([d[key] for _t, d in found], width)


def ee_euler(d: dict) -> list:
    if "ee_euler_zyx_rad" in d:
        return d["ee_euler_zyx_rad"]
    return list(zyx_from_rotation(np.asarray(d["ee_R_world"], float).reshape(3, 3)))


def ee_pairs(log: FlightLog):
    """Desired and actual EE pose at the ticks both are logged for (matched on log time):
    (t_s, x_e_d (n, 6), p_e (n, 3), phi_e (n, 3))."""
    desired = {t: d["x_e_d"] for t, d in rows_with(log, T.DESIRED_EE, "x_e_d")}
    t_s, xd, p, e = [], [], [], []
    for t, d in rows_with(log, T.TRUTH, "ee_p_world_m"):
        if t not in desired or ("ee_euler_zyx_rad" not in d and "ee_R_world" not in d):
            continue
        t_s.append(d.get("t_s", t * 1e-9))
        xd.append(desired[t])
        p.append(d["ee_p_world_m"])
        e.append(ee_euler(d))
    return np.array(t_s, dtype=float), vec(xd, 6), vec(p, 3), vec(e, 3)


def diverged_at(log: FlightLog) -> float | None:
    run = log.run_summary or {}
    t = run.get("diverged_at_s")
    return float(t) if isinstance(t, (int, float)) else None


# -- figure helpers ---------------------------------------------------------------------
def finish(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def mark_divergence(ax, t_div: float | None) -> None:
    if t_div is not None:
        ax.axvline(t_div, color="red", ls=":", lw=1.2, label=f"diverged at {t_div:.2f} s")


def time_axes(ax, t: np.ndarray) -> None:
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)
    if t.size and np.isfinite(t).any():
        lo, hi = float(np.nanmin(t)), float(np.nanmax(t))
        if hi > lo:
            ax.set_xlim(lo, hi)


def title(log: FlightLog) -> str:
    cfg = log.config
    scen = (cfg.get("scenario") or {}).get("name", "?")
    parts = [scen, flown_by(cfg),
             f"conditions {cfg.get('conditions_name', '?')}",
             f"seed {log.metadata.get('run', {}).get('seed', cfg.get('seed', '?'))}"]
    if not log.complete:
        parts.append("log cut short")
    return ", ".join(parts)


def tick_dt(log: FlightLog) -> float:
    """The control period of the flight (the run's configuration in the log)."""
    try:
        return 1.0 / float(log.config["conditions"]["control_rate_hz"])
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return 1.0 / shipped_control_rate_hz()
