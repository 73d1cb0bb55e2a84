"""The run's summary, again, from its flight log alone (docs/log-format.md, "The summary").

Every key of the run's own summary (its `--summary` JSON, which is also the log's
`summary` metadata) is one of three kinds:

- recomputed from the log's messages (`RECOMPUTED`): the metrics, by the same
  `FlightMetrics` as the run, fed from the logged ground truth, desired EE pose, applied
  commands and controller internals (in the wire run these are the values the telemetry
  carried, which is also what the run's own summary used), so the numbers are the run's
  exactly; `failsafe` (its `/wire/events` record); and the rotor saturation
  (`rotor_limits_n`, the flown vehicle's thrust limits [min, max] from the logged config,
  None for a vehicle without limits; `rotor_saturated_s`, per rotor the sum of the tick
  durations whose applied command is at or beyond a limit (the simulator's rule,
  `quadarm_sim.rotors.saturated_between`), over the ticks flown: the tick a divergence ends the run at is not);
  `world` (from the `/world/state` records, by the run's `WorldMetrics`; None in still air);
- read from the `run` metadata, written when the run started (`FROM_RUN_METADATA`):
  `config`, `code` (which code flew) and, for wire runs, `mode`;
- carried from the `summary` metadata (`CARRIED`), because no record holds them:
  `wall_time_s` and `rtf` (the wall clock), `wire` and `faults` (the processes' own
  counters: datagrams, frames, re-sends, latencies), `interrupted` (the signal that ended
  the run), and any key this module does not know.

A log that holds its summary gives exactly the run's keys, with the run's values. A log
cut short by a kill has no summary: it gives the keys of its transport, the carried ones
null, and `log_complete: false`.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np

from quadarm_sim.rotors import saturated_between as saturated  # numpy only, no Pinocchio
from quadarm_sim.vehicle import NO_LIMIT_N
from quadarm_sim.world_spec import NO_PAYLOAD
from quadarm_sitl.config import Divergence, SettledBand
from quadarm_sitl.flight.metrics import FlightMetrics
from quadarm_sitl.flight.world_metrics import WorldMetrics
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog

METRIC_KEYS = ("stable", "settled", "sim_time_s", "ee_pos_err_max_m", "ee_rot_err_max_rad",
               "ee_pos_err_final_m", "ee_rot_err_final_rad", "ik_pos_err_max_m",
               "ik_rot_err_max_rad", "rotor_thrust_min_n", "rotor_thrust_max_n",
               "rotor_limits_n", "rotor_saturated_s",
               "joint_torque_max_nm", "diverged_at_s", "divergence_reason", "divergence_kind")
SATURATION_KEYS = ("rotor_limits_n", "rotor_saturated_s")   # not in logs of before them
# the grasp's fields of a `/world/state` record and of `world`, not in logs of before them:
# their records read as of a world without a payload's grasp
GRASP_FIELDS = {"payload_grasp": NO_PAYLOAD, "payload_grasp_distance_m": 0.0}
RECOMPUTED = (*METRIC_KEYS, "failsafe", "controller_failed", "world")
FROM_RUN_METADATA = ("config", "mode", "code")
CARRIED = ("wall_time_s", "rtf", "wire", "faults", "interrupted")

# The keys of a summary, in the run's order, when the log has none to follow (cut short)
INPROC_KEYS = (METRIC_KEYS[:3] + ("wall_time_s", "rtf") + METRIC_KEYS[3:]
               + ("config", "code", "world", "failsafe", "controller_failed", "interrupted"))
WIRE_KEYS = INPROC_KEYS[:-3] + ("mode", "wire", "failsafe", "controller_failed", "interrupted",
                                "faults")


def rotor_limits(config: dict) -> tuple[float, float] | None:
    """The flown vehicle's rotor thrust limits (min, max) [N] from a run's resolved config;
    None when it has none (`RotorParams.has_limits`: both of magnitude NO_LIMIT_N or more,
    as 1e9 N) or the config lacks them."""
    try:
        rotors = config["vehicle"]["rotors"]
        lo, hi = float(rotors["thrust_min_n"]), float(rotors["thrust_max_n"])
    except (KeyError, TypeError, ValueError):
        return None
    return (lo, hi) if abs(lo) < NO_LIMIT_N or abs(hi) < NO_LIMIT_N else None


class LogUnreadable(ValueError):
    """The log lacks what the analysis needs (e.g. cut before its run metadata)."""


def failsafe_record(log: FlightLog) -> dict | None:
    """The failsafe as the simulator logged it when it engaged (the summary's `failsafe`),
    None when it never did."""
    for _t, ev in log.topic(T.WIRE_EVENTS):
        if ev.get("event") == "failsafe":
            return dict(ev["detail"])
    return None


def controller_failure_record(log: FlightLog) -> dict | None:
    """The summary's `controller_failed` from the log's `controller_failed` event (the
    tick it failed at, the reason), None when the controller never failed."""
    for t_ns, ev in log.topic(T.WIRE_EVENTS):
        if ev.get("event") == "controller_failed":
            return {"at_s": ev["t_s"], "reason": ev["detail"]["reason"]}
    return None


def recompute_metrics(log: FlightLog) -> tuple[FlightMetrics, dict]:
    cfg = log.config
    if "divergence" not in cfg or "conditions" not in cfg:
        raise LogUnreadable(f"{log.path}: no run metadata (not a quadarm-sitl log, or cut "
                            "before its first records)")
    metrics = FlightMetrics(Divergence(**cfg["divergence"]),
                            SettledBand(**cfg.get("settled", {})))
    dt = 1.0 / cfg["conditions"]["control_rate_hz"]
    # every per-tick topic is logged at log time = tick * dt: match on it
    desired = {t: np.array(d["x_e_d"]) for t, d in log.topic(T.DESIRED_EE)}
    commands = dict(zip((t for t, _d in log.topic(T.COMMANDS)), log.commands()))
    clik = {t: np.array(d["clik_error"]) for t, d in log.topic(T.INTERNALS) if "clik_error" in d}
    limits = rotor_limits(cfg)
    saturated_s = np.zeros(4)          # the ticks' durations added one by one, as the run
    sim_time = 0.0
    for (t_ns, _d), truth in zip(log.topic(T.TRUTH), log.truths()):
        if t_ns not in commands or t_ns not in desired:
            break                      # a log cut short mid-tick
        t = round(t_ns * 1e-9 / dt) * dt         # k * dt, as the run computed it
        if not metrics.record(truth, desired[t_ns], clik.get(t_ns), commands[t_ns]):
            sim_time = t
            break
        if limits is not None:         # the command flew for the tick (not the diverged one)
            saturated_s = saturated_s + dt * saturated(commands[t_ns].rotor_thrust_n, *limits)
        sim_time = t + dt
    failsafe = failsafe_record(log)
    if failsafe is not None:
        metrics.failsafe_ended(failsafe["engaged_at_s"], failsafe["reason"])
    return metrics, {"sim_time_s": sim_time, "failsafe": failsafe,
                     "controller_failed": controller_failure_record(log),
                     "rotor_limits_n": list(limits) if limits is not None else None,
                     "rotor_saturated_s": [float(v) for v in saturated_s]}


def recompute_world(log: FlightLog) -> dict | None:
    """The summary's `world` from the `/world/state` records (None: a still-air log), one
    record a tick as the run counted them. Records of before the grasp's fields give a
    `world` without them, as their run's."""
    records = log.topic(T.WORLD)
    if not records:
        return None
    world = WorldMetrics(tick_s=1.0 / log.config["conditions"]["control_rate_hz"])
    for _t, d in records:
        world.record(SimpleNamespace(**{**GRASP_FIELDS, **d}))
    summary = world.summary()
    if "payload_grasp" not in records[0][1]:
        return {k: v for k, v in summary.items() if k not in GRASP_FIELDS}
    return summary


def recompute_summary(log: FlightLog) -> dict:
    """The run's summary from the log: equal to the run's own, key for key (above)."""
    metrics, extra = recompute_metrics(log)
    wire = log.run_info.get("transport") == "wire"
    run = log.run_summary
    carried = run or {}
    ours = {k: v for k, v in metrics.summary(extra["sim_time_s"], 0.0, log.config).items()
            if k not in CARRIED}
    for k in ("failsafe", "controller_failed", *SATURATION_KEYS):
        ours[k] = extra[k]
    ours["world"] = recompute_world(log)
    if "code" in log.run_info:      # a log of before it: carried
        ours["code"] = json.loads(log.run_info["code"])
    if wire:
        mode = log.run_info.get("mode")
        if mode is not None:        # a log of before the `run` metadata had it: carried
            ours["mode"] = mode
    keys = list(run) if run is not None else list(WIRE_KEYS if wire else INPROC_KEYS)
    for k in SATURATION_KEYS:          # a summary of before them: in the place they have now
        if k not in keys:
            keys.insert(keys.index("rotor_thrust_max_n") + 1 + SATURATION_KEYS.index(k)
                        if "rotor_thrust_max_n" in keys else len(keys), k)
    summary = {k: ours[k] if k in ours else carried.get(k) for k in keys}
    if not log.complete:
        summary["log_complete"] = False
    return summary


def carried_keys(summary: dict) -> list[str]:
    """The keys of a summary from `recompute_summary` that were carried, not recomputed."""
    return [k for k in summary if k not in RECOMPUTED and k not in FROM_RUN_METADATA
            and k != "log_complete"]
