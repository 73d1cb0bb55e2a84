"""Flights on Ray: a local Ray instance on this machine, or a Ray cluster at an address.

Each flight is one Ray task (one CPU): it writes the flight's files into a folder of its
own on whichever node runs it, flies them as `quadarm-sitl run --config run.toml` would
(in process: the same `run_inproc`; over the wire: that very command, in its own network
namespace), and returns the summary (and the MCAP log's bytes when asked). The driver
(this process) keeps DIR: each finished flight's `flights/<id>/` (its files, summary.json,
flight.mcap) is written as it arrives, so a rerun skips what is there and Ctrl-C loses
nothing finished. A flight that fails is a summary too (`stable` false, `error`), retried
on a rerun; one that diverges is a result like any other.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import traceback
from pathlib import Path
from typing import Callable, Iterable

from quadarm_sitl.flight.summary import write_summary

from .spec import Flight, write_flight_files

SUMMARY = "summary.json"
WAIT_S = 0.5          # ray.wait in slices: Ctrl-C and SIGTERM are seen between them
CANCEL_SETTLE_S = 10.0  # after Ctrl-C: how long the cancelled flights get to end
LOG = "flight.mcap"


def fly(flight: Flight) -> tuple[dict, bytes | None]:
    """Fly one flight here (a Ray worker, or this process): its summary, and its log."""
    with tempfile.TemporaryDirectory(prefix=f"quadarm-flight-{flight.id}-") as tmp:
        run_toml = write_flight_files(flight, Path(tmp))
        log = Path(tmp) / LOG if flight.log else None
        try:
            summary = (_fly_inproc(run_toml, log) if flight.transport == "inproc"
                       else _fly_wire(flight, run_toml, log))
        except Exception as exc:                      # noqa: BLE001 - a row, not a crash
            summary = failed_summary(f"{type(exc).__name__}: {exc}",
                                     traceback.format_exc(limit=5))
        data = log.read_bytes() if log is not None and log.exists() else None
    return summary, data


def _fly_inproc(run_toml: Path, log: Path | None) -> dict:
    from quadarm_sitl.config import config_record, load_run_config
    from quadarm_sitl.flight.inproc import run_inproc
    cfg = load_run_config(run_toml)
    recorder = None
    if log is not None:
        from quadarm_sitl.flightlog.recorder import FlightRecorder
        recorder = FlightRecorder(log, config_record(cfg), cfg.seed, "inproc")
    summary = None
    try:
        summary = run_inproc(cfg, recorder=recorder)
    finally:
        if recorder:
            recorder.finish(summary)
    return summary


def _fly_wire(flight: Flight, run_toml: Path, log: Path | None) -> dict:
    """`quadarm-sitl run` over the wire, as a user would type it. Each pair runs in a
    private network namespace of its own (or on vcanN of a --instance where vcan is),
    so pairs side by side do not hear each other."""
    summary_path = run_toml.parent / SUMMARY
    cmd = [sys.executable, "-m", "quadarm_sitl.cli", "run", "--config", str(run_toml),
           "--transport", "wire", "--mode", flight.mode, "--quiet",
           "--instance", str(int(flight.id, 16) % 16), "--summary", str(summary_path)]
    cmd += ["--log", str(log)] if log is not None else ["--no-log"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600,
                          cwd=run_toml.parent)
    if summary_path.exists():
        return json.loads(summary_path.read_text())
    return failed_summary(f"quadarm-sitl run exited with {proc.returncode} and no summary",
                          (proc.stderr or proc.stdout)[-2000:])


def failed_summary(error: str, detail: str = "") -> dict:
    return {"stable": False, "error": error, "error_detail": detail,
            "divergence_reason": f"the flight failed: {error}"}


def finished(out: Path, flight: Flight) -> dict | None:
    """The flight's summary if it has flown (a failed one does not count: it is retried)."""
    path = out / "flights" / flight.id / SUMMARY
    if not path.exists():
        return None
    summary = json.loads(path.read_text())
    return None if summary.get("error") else summary


def keep(out: Path, flight: Flight, summary: dict, log: bytes | None) -> None:
    folder = out / "flights" / flight.id
    write_flight_files(flight, folder)
    (folder / "values.json").write_text(json.dumps(flight.values, indent=2) + "\n")
    if log is not None:
        (folder / LOG).write_bytes(log)
    write_summary(summary, folder / SUMMARY)         # last: its presence means "done"


_stopping: threading.Thread | None = None     # a Ray shutdown under way (see below)


def start_ray(address: str | None) -> Callable[[], None]:
    """Connect to the cluster at `address`, or start a local Ray instance with as many
    CPUs as this machine has, on 127.0.0.1. Returns what ends it (ray.shutdown: for a
    local instance, stops the processes it started; for a cluster, disconnects)."""
    import ray
    if _stopping is not None:
        _stopping.join()                      # the last session first ends
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(address="local", num_cpus=os.cpu_count() or 1, include_dashboard=False,
                 _node_ip_address="127.0.0.1", log_to_driver=False)
    return ray.shutdown


def run_flights(flights: Iterable[Flight], out: Path, address: str | None = None,
                progress: bool = True, on_result: Callable[[Flight, dict], None] | None = None
                ) -> dict[str, dict]:
    """Fly every flight not yet in `out` on Ray; return id -> summary of all of them (the
    ones already there included). KeyboardInterrupt: cancels what is running, keeps what
    has finished, and re-raises."""
    import ray
    from tqdm import tqdm

    flights = list(flights)
    results = {f.id: s for f in flights if (s := finished(out, f)) is not None}
    todo = [f for f in flights if f.id not in results]
    if not todo:
        return results
    stop = start_ray(address)
    remote_fly = ray.remote(num_cpus=1, max_retries=0)(fly)
    pending = {}
    try:
        pending = {remote_fly.remote(f): f for f in todo}
        with tqdm(total=len(flights), initial=len(results), unit="flight",
                  disable=not progress) as bar:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1, timeout=WAIT_S)
                if not done:
                    continue
                flight = pending.pop(done[0])
                try:
                    summary, log = ray.get(done[0])
                except ray.exceptions.RayError as exc:          # the worker died
                    summary, log = failed_summary(f"Ray: {type(exc).__name__}",
                                                  str(exc)[-2000:]), None
                keep(out, flight, summary, log)
                results[flight.id] = summary
                if on_result:
                    on_result(flight, summary)
                bar.update(1)
    finally:
        for ref in pending:
            ray.cancel(ref)
        if pending:     # let the cancelled flights' replies in before Ray shuts down: a
            # reply that reaches a driver tearing down aborts it inside Ray ("Tried to
            # complete task that was not pending")
            ray.wait(list(pending), num_returns=len(pending), timeout=CANCEL_SETTLE_S)
        _stop_in_background(stop)
    return results


def _stop_in_background(stop: Callable[[], None]) -> None:
    """Ray's shutdown takes a second or two: it runs in a thread of its own while the
    caller writes the table and the report (off the critical path). The thread is not a
    daemon: the interpreter waits for it at exit, and start_ray waits for it too."""
    global _stopping
    _stopping = threading.Thread(target=stop, name="ray-shutdown")
    _stopping.start()
