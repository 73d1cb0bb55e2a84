"""Flights on Ray: a local Ray instance on this machine, or a Ray cluster at an address.

Each flight is one Ray task (one CPU, two for a wire flight; retried when its worker or
node dies): it writes the flight's files into a folder of its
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
import logging
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path
from typing import Callable, Iterable

from quadarm_sitl.code_version import code_version
from quadarm_sitl.flight.summary import write_summary

from .ray_token import auth_mode_problem, refusal
from .spec import Flight, write_flight_files

log = logging.getLogger(__name__)

SUMMARY = "summary.json"
WAIT_S = 0.5          # ray.wait in slices: Ctrl-C and SIGTERM are seen between them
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

# A flight is safe to fly again (it writes only its own temporary folder and returns its
# summary by value): one whose worker or node dies is resubmitted by Ray this many times
# before it comes back as a failed row (`Ray: ...` in its `error`).
MAX_RETRIES = 3
IN_FLIGHT_PER_CPU = 2       # flights submitted ahead of the results: twice the CPUs


class ClusterRefused(RuntimeError):
    """Ray cannot fly this driver's flights, and nothing flew: a configuration error, its
    message one line naming the fix."""


class CodeMismatch(ClusterRefused):
    """A node of the cluster runs other code than the driver (quadarm_sitl.code_version)."""


class TokenRefused(ClusterRefused):
    """Ray refused this driver's token, or its lack of one, or its RAY_AUTH_MODE
    (quadarm_sitl.sweeps.ray_token)."""


def start_ray(address: str | None) -> Callable[[], None]:
    """Connect to the cluster at `address`, or start a local Ray instance (Ray counts the
    CPUs this process may use, container and cpuset limits included) on 127.0.0.1; then
    check that every node runs the driver's code (TokenRefused, CodeMismatch: nothing
    flew). Returns what ends it (ray.shutdown: for a local instance, stops the processes
    it started; for a cluster, disconnects). ray.init installs a SIGTERM handler of its
    own: the caller's is put back."""
    import ray
    if (problem := auth_mode_problem()) is not None:
        raise TokenRefused(problem)
    if _stopping is not None:
        _stopping.join()                      # the last session first ends
    sigterm = signal.getsignal(signal.SIGTERM)
    try:
        _init(address)
    except ray.exceptions.AuthenticationError as exc:
        ray.shutdown()                        # what the refused connection left, if any
        raise TokenRefused(refusal(address)) from exc
    finally:
        if sigterm is not None:
            signal.signal(signal.SIGTERM, sigterm)
    try:
        check_nodes_code()
    except BaseException:
        ray.shutdown()
        raise
    return ray.shutdown


def _init(address: str | None) -> None:
    import ray
    if address and address.startswith("ray://"):
        _connect_client(address)
    elif address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(address="local", include_dashboard=False, _node_ip_address="127.0.0.1",
                 log_to_driver=False)


CLIENT_CONNECT_ATTEMPTS = 5


def _connect_client(address: str) -> None:
    """Ray Client (`ray://`): the head's proxier starts a server for each driver, and that
    start fails now and then (ray-project/ray#63202: the server dies in its fork; about
    one connection in three on a busy 2-core machine). Each failure ends cleanly with
    ConnectionAbortedError: the connection is tried again, a few times."""
    import ray
    for attempt in range(1, CLIENT_CONNECT_ATTEMPTS + 1):
        try:
            ray.init(address=address, log_to_driver=False)
            return
        except ConnectionAbortedError as exc:
            ray.shutdown()                    # what the failed connection left, if any
            if attempt == CLIENT_CONNECT_ATTEMPTS:
                raise
            log.warning("Ray Client at %s: the server did not start (%s); trying again "
                        "(%d of %d)", address, str(exc).splitlines()[0], attempt + 1,
                        CLIENT_CONNECT_ATTEMPTS)
            time.sleep(1.0)


def _node_code() -> dict:
    """The code of the node this runs on (a plain function for Ray to ship: code_version
    is a cached one)."""
    return code_version()


def check_nodes_code(timeout_s: float = 120.0) -> None:
    """A probe task on every alive node (pinned to it, no CPU asked): each must report
    the driver's package version and source hash; CodeMismatch names those that do not."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    probe = ray.remote(num_cpus=0, max_retries=0)(_node_code)
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    refs = {probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
        n["NodeID"], soft=False)).remote(): n for n in nodes}
    ours = code_version()
    differ = []
    for ref, node in refs.items():
        try:
            theirs = ray.get(ref, timeout=timeout_s)
        except ray.exceptions.RayError as exc:
            if isinstance(exc, ray.exceptions.NodeDiedError) or not any(
                    n["NodeID"] == node["NodeID"] and n.get("Alive") for n in ray.nodes()):
                continue                      # gone since it was listed: it flies nothing
            raise CodeMismatch(f"the node at {node['NodeManagerAddress']} (node "
                               f"{node['NodeID'][:8]}) did not answer the code probe: "
                               f"{type(exc).__name__}") from None
        if theirs != ours:
            differ.append(f"{node['NodeManagerAddress']} (node {node['NodeID'][:8]}): "
                          f"version {theirs['version']}, sources "
                          f"{theirs['source_sha256'][:12]}")
    if differ:
        raise CodeMismatch(
            f"these nodes run other code than this driver (version {ours['version']}, "
            f"sources {ours['source_sha256'][:12]}): {'; '.join(differ)}; install the same "
            "checkout on every node (docs/sweeps.md)")


def flight_cpus(transport: str) -> int:
    """What one flight asks of a node: a wire flight is two processes (the simulator and
    the controller), an in-process one is one; never more than the largest node has (a
    cluster of one-CPU nodes still flies wire flights, one a node)."""
    import ray
    largest = max((n["Resources"].get("CPU", 0) for n in ray.nodes() if n.get("Alive")),
                  default=1)
    return int(max(1, min(2 if transport == "wire" else 1, largest)))


def in_flight_limit() -> int:
    """How many flights are submitted ahead of the results: enough to keep every CPU of
    the cluster busy, few enough that the driver's work per result does not grow with
    the sweep."""
    import ray
    cpus = int(ray.cluster_resources().get("CPU", 1))
    return max(4, IN_FLIGHT_PER_CPU * cpus)


def remote_fly(transport: str):
    import ray
    return ray.remote(num_cpus=flight_cpus(transport), max_retries=MAX_RETRIES)(fly)


def ready_results(refs: list, timeout_s: float = WAIT_S) -> list:
    """The refs that are done: waits for the first (at most timeout_s), then takes every
    other one already done, without waiting (one batch a wake-up)."""
    import ray
    done, rest = ray.wait(refs, num_returns=1, timeout=timeout_s)
    if done and rest:
        more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
        done += more
    return done


def result_of(ref) -> tuple[dict, bytes | None]:
    """A flight's (summary, log), or a failed row when Ray lost it after its retries."""
    import ray
    try:
        return ray.get(ref)
    except ray.exceptions.RayError as exc:          # its worker or node died, again
        return failed_summary(f"Ray: {type(exc).__name__}", str(exc)[-2000:]), None


def run_flights(flights: Iterable[Flight], out: Path, address: str | None = None,
                progress: bool = True, on_result: Callable[[Flight, dict], None] | None = None
                ) -> dict[str, dict]:
    """Fly every flight not yet in `out` on Ray; return id -> summary of all of them (the
    ones already there included). At most `in_flight_limit()` are submitted at a time.
    KeyboardInterrupt: keeps what has finished, leaves what is running to the shutdown, and
    re-raises."""
    from tqdm import tqdm

    from quadarm_sitl.exits import raise_if_stopped

    flights = list(flights)
    results = {f.id: s for f in flights if (s := finished(out, f)) is not None}
    todo = [f for f in flights if f.id not in results]
    if not todo:
        return results
    stop = start_ray(address)
    pending = {}
    try:
        fly_on = {t: remote_fly(t) for t in {f.transport for f in todo}}
        limit = in_flight_limit()
        queue = iter(todo)
        with tqdm(total=len(flights), initial=len(results), unit="flight",
                  disable=not progress) as bar:
            while True:
                raise_if_stopped()          # a stop whose KeyboardInterrupt was lost
                for flight in queue:
                    pending[fly_on[flight.transport].remote(flight)] = flight
                    if len(pending) >= limit:
                        break
                if not pending:
                    break
                for ref in ready_results(list(pending)):
                    flight = pending.pop(ref)
                    summary, log = result_of(ref)
                    keep(out, flight, summary, log)
                    results[flight.id] = summary
                    if on_result:
                        on_result(flight, summary)
                    bar.update(1)
    finally:
        # interrupted (or failed): the flights still flying are not cancelled (Ray's
        # cancel races the completion of a task that is just finishing and aborts the
        # driver, "Tried to complete task that was not pending", ray-project/ray#54260);
        # the shutdown ends them (a local instance's workers stop with it; a cluster's
        # workers of this driver's job stop when it disconnects). Their references are
        # dropped first: one freed after the shutdown would reach a core worker that is
        # gone, and Ray ends the process.
        pending.clear()
        _stop_in_background(stop)
    return results


def _stop_in_background(stop: Callable[[], None]) -> None:
    """Ray's shutdown takes a second or two: it runs in a thread of its own while the
    caller writes the table and the report (off the critical path). The thread is not a
    daemon: the interpreter waits for it at exit, and start_ray waits for it too."""
    global _stopping
    _stopping = threading.Thread(target=stop, name="ray-shutdown")
    _stopping.start()
