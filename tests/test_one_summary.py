"""One summary: the run's `--summary` JSON, the `summary` metadata of its
MCAP and `quadarm-sitl analyze`'s summary.json are one and the same, key for key, for a
finished, a failsafe (diverged, in process) and an interrupted run, over the wire and in
process; the keys no record holds (wall clock, the processes' counters, the signal) are
carried from the log's metadata, every other one is recomputed from the records; topic
names live in one module; reading a log does not load Pinocchio."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from netns import have_netns
from quadarm_sitl.analysis.recompute import (CARRIED, FROM_RUN_METADATA, RECOMPUTED,
                                             carried_keys, recompute_summary)
from quadarm_sitl.flight.summary import clean
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import read_log
from quadarm_sitl.flightlog.recorder import JSON_CHANNELS, PROTOBUF_CHANNELS
from quadarm_sitl.wire.reports import ControllerWatch, await_controller_report, merge

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
PACKAGE = Path(__file__).resolve().parents[1] / "quadarm_sitl"
HAVE_NETNS = have_netns()
needs_netns = pytest.mark.skipif(not HAVE_NETNS, reason="the wire run needs a private "
                                 "network namespace (unshare -rn)")
SHORT = ["--scenario", "builtin:short_hop"]
# name -> (argv, expected exit status); the interrupted ones are stopped by a signal
RUNS = {
    "wire": (["--transport", "wire", *SHORT], 0),
    "wire_failsafe": (["--transport", "wire", *SHORT, "--fault", "kill.controller_at_s=1"], 1),
    "wire_sigint": (["--transport", "wire", *SHORT], 130),
    "wire_sigterm": (["--transport", "wire", *SHORT], 130),
    "wire_realtime": (["--transport", "wire", *SHORT, "--mode", "realtime"], None),
    "inproc": (["--transport", "inproc", *SHORT], 0),
    "inproc_diverged": (["--transport", "inproc", *SHORT, "--gains", "table2"], 1),
    "inproc_sigterm": (["--transport", "inproc", *SHORT], 130),
}
WIRE_RUNS = [n for n in RUNS if n.startswith("wire")]
REALTIME_RUNS = ["wire_realtime"]        # flown in the suite's real-time phase, alone


def _marks(name: str) -> list:
    if name in REALTIME_RUNS:
        return [needs_netns, pytest.mark.realtime]
    return [needs_netns] if name in WIRE_RUNS else []


ALL_RUNS = [pytest.param(n, marks=_marks(n)) for n in RUNS]


def _start(tmp: Path, name: str) -> subprocess.Popen:
    argv, _rc = RUNS[name]
    return subprocess.Popen([*CLI, "run", *argv, "--quiet", "--log", str(tmp / f"{name}.mcap"),
                             "--summary", str(tmp / f"{name}.json")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _interrupt(proc: subprocess.Popen, log: Path, sig: signal.Signals) -> None:
    """Once the log holds a few chunks (well before the 4 s flight ends): SIGINT as a
    terminal's Ctrl-C sends it (to the run's process group), SIGTERM as `kill` does (to
    the run alone)."""
    end = time.monotonic() + 120
    while not (log.exists() and log.stat().st_size > 200_000):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "the log did not grow"
        time.sleep(0.02)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)


def _finish(name: str, proc: subprocess.Popen) -> None:
    out, err = proc.communicate(timeout=300)
    expected = RUNS[name][1]
    if expected is None:                       # real time on a busy machine: either
        expected = (0, 1)
    assert proc.returncode in (expected if isinstance(expected, tuple) else (expected,)), \
        f"{name}: exit {proc.returncode}\n{out}\n{err}"


def _flown(tmp: Path, names: list[str]) -> dict:
    return {n: (tmp / f"{n}.mcap", json.loads((tmp / f"{n}.json").read_text())) for n in names}


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict:
    """name -> (log path, the run's --summary): every flight but the real-time one, at
    once (a lockstep flight is the same however busy the machine)."""
    tmp = tmp_path_factory.mktemp("flights")
    names = [n for n in RUNS if n not in REALTIME_RUNS and (HAVE_NETNS or n not in WIRE_RUNS)]
    procs = {n: _start(tmp, n) for n in names if n.startswith("inproc")}
    _interrupt(procs["inproc_sigterm"], tmp / "inproc_sigterm.mcap", signal.SIGTERM)
    wire = {n: _start(tmp, n) for n in names if n in WIRE_RUNS}
    for name, proc in wire.items():
        if name.endswith(("_sigint", "_sigterm")):
            _interrupt(proc, tmp / f"{name}.mcap",
                       signal.SIGINT if name.endswith("_sigint") else signal.SIGTERM)
    procs |= wire
    for name, proc in procs.items():
        _finish(name, proc)
    return _flown(tmp, names)


@pytest.fixture(scope="module")
def realtime_flights(tmp_path_factory) -> dict:
    """The real-time flights, as `flights`: one at a time, for the tests marked realtime
    only (the suite's real-time phase)."""
    tmp = tmp_path_factory.mktemp("realtime_flights")
    for name in REALTIME_RUNS:
        _finish(name, _start(tmp, name))
    return _flown(tmp, REALTIME_RUNS)


def _analyse(flights: dict, tmp_path_factory) -> dict:
    """name -> analyze's summary.json (the command, as a user runs it)."""
    folders = {name: tmp_path_factory.mktemp(f"analysis_{name}") for name in flights}
    procs = {name: subprocess.Popen([*CLI, "analyze", str(log), "--out", str(folders[name]),
                                     "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
             for name, (log, _summary) in flights.items()}
    out = {}
    for name, proc in procs.items():
        _stdout, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        out[name] = json.loads((folders[name] / "summary.json").read_text())
    return out


@pytest.fixture(scope="module")
def analysed(flights, tmp_path_factory) -> dict:
    return _analyse(flights, tmp_path_factory)


@pytest.fixture(scope="module")
def realtime_analysed(realtime_flights, tmp_path_factory) -> dict:
    return _analyse(realtime_flights, tmp_path_factory)


@pytest.fixture
def flight(request, name) -> tuple[Path, dict]:
    """(log path, summary) of the run `name`, from the fixture that flies it."""
    return request.getfixturevalue(
        "realtime_flights" if name in REALTIME_RUNS else "flights")[name]


@pytest.fixture
def analysis(request, name) -> dict:
    """analyze's summary.json of the run `name`."""
    return request.getfixturevalue(
        "realtime_analysed" if name in REALTIME_RUNS else "analysed")[name]


def _as_json(value):
    return json.loads(json.dumps(clean(value)))


@pytest.mark.parametrize("name", ALL_RUNS)
def test_analyze_the_summary_metadata_and_the_run_summary_are_one(flight, analysis, name):
    log, summary = flight
    in_log = read_log(log).run_summary
    assert analysis == summary, name
    assert in_log == summary, name
    assert list(analysis) == list(summary)                   # the same keys, in order too


@pytest.mark.parametrize("name", ALL_RUNS)
def test_each_kind_of_run_says_what_it_was(flight, name):
    _log, s = flight
    wire = name.startswith("wire")
    assert ("wire" in s) == ("faults" in s) == ("mode" in s) == wire and "failsafe" in s
    if name.endswith(("_sigint", "_sigterm")):
        assert s["interrupted"]["signal"] == ("SIGINT" if name.endswith("_sigint") else "SIGTERM")
        assert 0 < s["interrupted"]["at_s"] == s["sim_time_s"] < 4.0
    else:
        assert s["interrupted"] is None
    if name == "wire_failsafe":
        assert s["failsafe"]["reason"].startswith("the controller is lost: its process")
        assert not s["stable"]
    if name == "inproc_diverged":
        assert not s["stable"] and s["diverged_at_s"] < 4.0
    if wire:        # the final, merged summary: the controller's report is in (when it wrote one)
        assert "simulator" not in s["wire"] and s["wire"]["can_interface"]
        assert s["mode"] == ("realtime" if name == "wire_realtime" else "lockstep")
        if name == "wire_failsafe":                # killed by the fault: no report
            assert "controller" not in s["wire"]
        else:
            assert s["wire"]["controller"]["steps"] > 0
        assert ("realtime" in s["wire"]) == (name == "wire_realtime")


@pytest.mark.parametrize("name", ALL_RUNS)
def test_only_the_keys_no_record_holds_are_carried(flight, name):
    """A log whose `summary` metadata lies in every key: the recomputed keys still come out
    as the run's (from the records and the `run` metadata), the carried ones as the lie."""
    log_path, summary = flight
    log = read_log(log_path)
    lie = {k: "not the run's" for k in summary}
    log.metadata["summary"] = {"json": json.dumps(lie)}
    again = _as_json(recompute_summary(log))
    carried = carried_keys(again)
    wall_clock, the_signal = {"wall_time_s", "rtf"}, {"interrupted"}
    wire_accounts = {"wire", "faults"} if name.startswith("wire") else set()
    assert set(carried) == wall_clock | the_signal | wire_accounts == set(CARRIED) & set(summary)
    for k in summary:
        if k in carried:
            assert again[k] == "not the run's", k
        else:
            assert k in RECOMPUTED or k in FROM_RUN_METADATA, k
            assert again[k] == summary[k], k


@needs_netns
def test_a_log_cut_short_gives_the_same_keys_with_the_carried_ones_null(flights, tmp_path):
    log_path, summary = flights["wire"]
    cut = tmp_path / "cut.mcap"
    data = log_path.read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    s = _as_json(recompute_summary(read_log(cut)))
    assert list(s) == list(summary) + ["log_complete"] and s["log_complete"] is False
    assert all(s[k] is None for k in carried_keys(s))
    assert s["mode"] == "lockstep" and s["failsafe"] is None and 0 < s["sim_time_s"] < 4.0


@needs_netns
def test_merge_is_made_once_by_the_simulator(flights):
    _log, summary = flights["wire"]
    assert merge(summary, None) == summary
    assert merge(summary, {"steps": 0}) == summary


def test_the_controllers_report_is_waited_for_only_while_it_can_come(tmp_path):
    report = tmp_path / "controller.json"
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        watch = ControllerWatch(child.pid)
        assert watch.alive()
        t0 = time.monotonic()                      # nothing comes: the bound, then None
        assert await_controller_report(report, watch, timeout_s=0.4) is None
        assert 0.35 < time.monotonic() - t0 < 2.0

        def write_late():                         # half a file first: not taken
            time.sleep(0.2)
            report.write_text('{"steps": ')
            time.sleep(0.2)
            report.write_text('{"steps": 7}')
        writer = threading.Thread(target=write_late)
        writer.start()
        assert await_controller_report(report, watch, timeout_s=10) == {"steps": 7}
        writer.join()
        report.unlink()
        child.kill()
        child.wait()
        t0 = time.monotonic()                      # ended without a report: no wait
        assert not watch.alive()
        assert await_controller_report(report, watch, timeout_s=10) is None
        assert time.monotonic() - t0 < 0.5
        watch.close()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


# -- topic names: one module ---------------------------------------------------------------
def test_the_recorder_writes_the_topics_of_the_topics_module():
    assert tuple(JSON_CHANNELS) == T.JSON and tuple(PROTOBUF_CHANNELS) == T.PROTOBUF
    assert set(T.ALL) == set(T.JSON) | set(T.PROTOBUF) and len(set(T.ALL)) == len(T.ALL)


@needs_netns
def test_a_wire_log_holds_every_topic_and_an_inproc_log_no_wire_one(flights):
    with_messages = lambda path: set(read_log(path).messages)          # noqa: E731
    still_air = set(T.ALL) - set(T.WORLD_TOPICS)        # the world's: scenarios with one
    assert with_messages(flights["wire_failsafe"][0]) == still_air
    assert with_messages(flights["inproc"][0]) == (set(T.FLIGHT) | set(T.STATUS)
                                                   | set(T.PROTOBUF)) & still_air


def test_no_module_of_the_log_or_the_analysis_spells_a_topic_itself():
    """The recorder, the reader, the exports, the analysis and the CLI name topics through
    `quadarm_sitl.flightlog.topics` only."""
    spelled = re.compile("|".join(re.escape(f'"{t}"') for t in T.ALL))
    files = [*(PACKAGE / "flightlog").glob("*.py"), *(PACKAGE / "analysis").glob("*.py"),
             PACKAGE / "cli.py"]
    offenders = {f.name: spelled.findall(f.read_text()) for f in files
                 if f.name != "topics.py" and spelled.search(f.read_text())}
    assert not offenders


# -- reading a log does not load the plant ----------------------------------------------------
CHECK_NO_PINOCCHIO = r"""
import sys, traceback
loaded_from = []

class Spy:
    def find_spec(self, name, path=None, target=None):
        if name == "pinocchio" and not loaded_from:
            loaded_from.append([f"{f.filename}:{f.lineno}" for f in traceback.extract_stack()
                                if "quadarm" in f.filename or "/sim/" in f.filename])
        return None

sys.meta_path.insert(0, Spy())
from quadarm_sitl.cli import main
for argv in sys.argv[1:]:
    assert main(argv.split()) == 0, argv
print("PINOCCHIO", "pinocchio" in sys.modules, loaded_from)
"""


@needs_netns
def test_analyze_export_and_recover_do_not_load_pinocchio(flights, tmp_path):
    log = str(flights["wire"][0])
    proc = subprocess.run([sys.executable, "-c", CHECK_NO_PINOCCHIO,
                           f"analyze {log} --out {tmp_path / 'a'} --quiet",
                           f"export {log} --tlog {tmp_path / 'x.tlog'} "
                           f"--candump {tmp_path / 'x.log'}",
                           f"recover {log} -o {tmp_path / 'r.mcap'}"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("PINOCCHIO")][-1]
    assert line.startswith("PINOCCHIO False"), f"pinocchio imported via {line}"
