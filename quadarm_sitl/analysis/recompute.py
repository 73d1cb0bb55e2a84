"""The run's summary metrics, recomputed from its flight log alone.

The same `FlightMetrics` as the run, fed from the logged ground truth, desired EE pose,
applied commands and controller internals (in the wire run these are the values the
telemetry carried, which is also what the run's own summary used), so the numbers are
the run's exactly.
"""

from __future__ import annotations

import numpy as np

from quadarm_sitl.config import Divergence
from quadarm_sitl.flightlog.reader import FlightLog
from quadarm_sitl.flight.metrics import FlightMetrics

METRIC_KEYS = ("stable", "sim_time_s", "ee_pos_err_max_m", "ee_rot_err_max_rad",
               "ee_pos_err_final_m", "ee_rot_err_final_rad", "ik_pos_err_max_m",
               "ik_rot_err_max_rad", "rotor_thrust_min_n", "rotor_thrust_max_n",
               "joint_torque_max_nm", "diverged_at_s", "divergence_reason")


class LogUnreadable(ValueError):
    """The log lacks what the analysis needs (e.g. cut before its run metadata)."""


def recompute_metrics(log: FlightLog) -> tuple[FlightMetrics, dict]:
    cfg = log.config
    if "divergence" not in cfg or "conditions" not in cfg:
        raise LogUnreadable(f"{log.path}: no run metadata (not a quadarm-sitl log, or cut "
                            "before its first records)")
    metrics = FlightMetrics(Divergence(**cfg["divergence"]))
    dt = 1.0 / cfg["conditions"]["control_rate_hz"]
    # every per-tick topic is logged at log time = tick * dt: match on it
    desired = {t: np.array(d["x_e_d"]) for t, d in log.topic("/desired/ee")}
    commands = dict(zip((t for t, _d in log.topic("/commands/applied")), log.commands()))
    clik = {t: np.array(d["clik_error"]) for t, d in log.topic("/controller/internals")}
    sim_time = 0.0
    for (t_ns, _d), truth in zip(log.topic("/truth/state"), log.truths()):
        if t_ns not in commands or t_ns not in desired:
            break                      # a log cut short mid-tick
        t = round(t_ns * 1e-9 / dt) * dt         # k * dt, as the run computed it
        if not metrics.record(truth, desired[t_ns], clik.get(t_ns), commands[t_ns]):
            sim_time = t
            break
        sim_time = t + dt
    for _t, ev in log.topic("/wire/events"):
        if ev["event"] == "failsafe" and metrics.diverged_at_s is None:
            metrics.diverged_at_s = ev["detail"]["engaged_at_s"]
            metrics.divergence_reason = "failsafe: " + ev["detail"]["reason"]
    return metrics, {"sim_time_s": sim_time}


def recompute_summary(log: FlightLog) -> dict:
    """The summary's metric keys (and the run's wall time, when the log has it)."""
    metrics, extra = recompute_metrics(log)
    run = log.run_summary or {}
    wall = run.get("wall_time_s") or 0.0
    summary = metrics.summary(extra["sim_time_s"], wall, log.config)
    if not wall:
        summary["wall_time_s"] = summary["rtf"] = None
    summary["log_complete"] = log.complete
    return summary
