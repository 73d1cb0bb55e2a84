"""The run's one summary from the two processes' reports (docs/log-format.md, "The
summary"): the simulator waits, bounded, for the controller's report (`ControllerWatch`,
`await_controller_report`) and `merge` makes the summary that goes into the log and to
`--summary`, the wire's streams and the faults' section included."""

from __future__ import annotations

import json
import logging
import os
import select
import time
from pathlib import Path

log = logging.getLogger(__name__)

REPORT_WAIT_S = 3.0        # the controller ends ~0.3 s after EndOfRun: a bound, not a pause


class ControllerWatch:
    """Whether the controller process still runs. A pidfd, opened when the simulator starts
    (while the controller surely runs), pins that process: a pid reused later is never
    taken for it. Without a pid, or without pidfds (Linux < 5.3): not known, taken as
    running (the wait is bounded)."""

    def __init__(self, pid: int | None):
        self.pid = pid
        self._fd, self._gone = None, False
        if pid is None:
            return
        try:
            self._fd = os.pidfd_open(pid)
        except ProcessLookupError:
            self._gone = True
        except OSError as exc:
            log.debug("pidfd_open(%d): %s; the controller's end is polled instead", pid, exc)

    @property
    def selectable(self) -> bool:
        """Whether select() can wait for the end (a pidfd is open): `fileno()` then."""
        return self._fd is not None

    def fileno(self) -> int:
        return self._fd

    def alive(self) -> bool:
        if self._fd is not None and not self._gone:
            self._gone = bool(select.select([self._fd], [], [], 0)[0])   # readable: exited
        return not self._gone

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _load_report(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):              # not there yet, or being written
        return None


def await_controller_report(path: str | Path, watch: ControllerWatch | None = None,
                            timeout_s: float = REPORT_WAIT_S) -> dict | None:
    """The controller's report once it is written (whole: it parses), at most `timeout_s`
    from now; None at once when the controller has ended without writing one."""
    path = Path(path)
    end = time.monotonic() + timeout_s
    while True:
        report = _load_report(path)
        if report is not None:
            return report
        if not (watch is None or watch.alive()) or time.monotonic() >= end:
            return _load_report(path)          # written just before it ended
        time.sleep(0.01)


def wire_streams(sim: dict, controller: dict | None) -> dict:
    """Per stream: transmissions by one side (re-sends included), arrivals at the other.

    MAVLink: `sent` counts datagrams (one message each), `messages` the distinct messages;
    `received` counts every accepted arrival, HEARTBEATs included. dropped = sent -
    received - malformed (duplicates, if injected, make it smaller)."""
    def stream(tx: dict, rx: dict | None, mavlink: bool) -> dict:
        if mavlink:
            out = {"sent": tx["datagrams_sent"],
                   "messages": tx["mavlink"]["sent"] + tx["mavlink"]["heartbeat_sent"]}
        else:
            out = {"sent": tx["can"]["sent"]}
        if rx is not None:
            if mavlink:
                m = rx["mavlink"]
                out.update(received=m["received"] + m["heartbeat"], malformed=m["malformed"],
                           heartbeats_received=m["heartbeat"],
                           unexpected_sender=m["unexpected_sender"], unknown=m["unknown"])
            else:       # the receiver's joint-bus accounts (SPEC.md, what a receiver accepts)
                out.update({k: rx["can"].get(k, 0) for k in (
                    "received", "malformed", "foreign", "unreadable", "out_of_window")})
            out["dropped"] = max(0, out["sent"] - out["received"] - out["malformed"])
        return out

    c = controller
    return {
        "mavlink_sim_to_controller": stream(sim, c, True),
        "mavlink_controller_to_sim": (stream(c, sim, True) if c
                                      else {"received": sim["mavlink"]["received"]}),
        "can_joint_state": stream(sim, c, False),
        "can_joint_torque": (stream(c, sim, False) if c
                             else {"received": sim["can"]["received"]}),
    }


def merged(summary: dict) -> bool:
    """A summary `merge` made (the simulator's own report keeps its counters under
    `wire.simulator`)."""
    return "simulator" not in (summary.get("wire") or {})


def merge(sim: dict, controller: dict | None) -> dict:
    """The run's summary: the simulator's metrics and report, the controller's report, the
    wire and faults sections. The one merge of a run: the simulator makes it before it
    finishes its log (`quadarm-sitl sim --controller-report`), so a summary merged already
    is returned as it is (a copy), whatever `controller` is."""
    out = dict(sim)
    if merged(out):
        return out
    wire = dict(out["wire"])
    sides = wire.pop("simulator")
    wire.update(wire_streams(sides, controller))
    if controller:
        wire["controller"] = {k: controller.get(k) for k in (
            "steps", "skipped_ticks", "rates_hz", "forged_end_of_run")}
    wire["cpus"] = {"simulator": sides.get("cpu"),                 # null: not pinned
                    "controller": (controller or {}).get("cpu")}
    wire["cpu_time_s"] = {                  # each process's, from tick 0 to its report
        "simulator": sides.get("cpu_time_s"),
        "simulator_wire": sides.get("wire_cpu_s"),           # of it: the wire's work
        "controller": (controller or {}).get("cpu_time_s"),
        "controller_step": (controller or {}).get("step_cpu_s")}   # of it: the step's
    if sides.get("ground_station") is not None:
        wire["ground_station"] = sides["ground_station"]
    if sides.get("requests_answered"):       # answers to the controller's own requests
        wire["requests_answered"] = sides["requests_answered"]
    out["wire"] = wire
    out["faults"] = faults_section(out.get("config", {}).get("faults", {}), sides,
                                   controller, wire)
    return out


def faults_section(config: dict, sim: dict, controller: dict | None, wire: dict) -> dict:
    """Injected (by each sender) and observed (at each receiver) per stream."""
    injected = dict(sim.get("faults_injected", {}))
    injected.update((controller or {}).get("faults_injected", {}))
    observed = {
        "udp.sim_to_controller": wire["mavlink_sim_to_controller"],
        "udp.controller_to_sim": wire["mavlink_controller_to_sim"],
        "can.sim_to_controller": wire["can_joint_state"],
        "can.controller_to_sim": wire["can_joint_torque"],
    }
    observed = {k: {f: v.get(f) for f in ("sent", "received", "dropped", "malformed",
                                          "foreign", "unreadable", "out_of_window") if f in v}
                for k, v in observed.items()}
    observed["lockstep"] = {k: wire["lockstep"][k] for k in ("stalls", "resends", "missed",
                                                             "failsafe_ticks")}
    observed["foreign_datagrams"] = {"at_simulator": sim.get("foreign_datagrams", 0),
                                     "at_controller": (controller or {}).get("foreign_datagrams")}
    observed["input_checks"] = sim.get("input_checks", {})
    observed["max_command_age_s"] = wire.get("max_command_age_s")
    return {"config": config, "injected": injected,
            "sensor": sim.get("sensor_faults", {}), "observed": observed}
