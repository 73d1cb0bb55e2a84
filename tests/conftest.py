"""Suite-wide guard: no test may leave a process of its own behind.

A test checks, and ends, only what it started itself: the descendants of this pytest
process. Nothing else on the machine is ever signalled (another checkout's suite, a user's
flight beside the tests), whatever its command line says.

So that descendants stay findable when their parent dies (the run inside an `unshare -rn`
namespace whose `run` was SIGKILLed, a daemon a test forgot), pytest makes itself a child
subreaper (Linux prctl PR_SET_CHILD_SUBREAPER): orphans of its tree are re-parented to
pytest, not to init. An orphan seen here under its first parent and exited since is
reaped by the guard (no Popen waits for it); others stay zombies until pytest exits.
"""

from __future__ import annotations

import ctypes
import os
import signal
import time
from pathlib import Path

import pytest

import realtime_pace

PR_SET_CHILD_SUBREAPER = 36
LEFT_BEHIND_GRACE_S = 5.0

# (pid, start time) -> the parent pid last seen: an exited child of pytest that was last
# seen with another parent is an orphan re-parented here, which only this guard can reap
_last_parent: dict[tuple[int, int], int] = {}


def _become_subreaper() -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(ppid, state, start time in clock ticks) of a process, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()   # after "pid (comm) "
    return int(fields[1]), fields[0], int(fields[19])


def cmdline(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return "?"
    return raw.replace(b"\0", b" ").decode(errors="replace").strip() or "?"


def descendants(root: int | None = None) -> dict[tuple[int, int], tuple[int, str]]:
    """Every process below `root` (default: this pytest): (pid, start time) -> (ppid,
    state). Zombies are included (state "Z"); the callers decide."""
    root = os.getpid() if root is None else root
    table = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None:
                table[int(entry.name)] = st
    children: dict[int, list[int]] = {}
    for pid, (ppid, _state, _start) in table.items():
        children.setdefault(ppid, []).append(pid)
    found, todo = {}, list(children.get(root, []))
    while todo:
        pid = todo.pop()
        ppid, state, start = table[pid]
        found[(pid, start)] = (ppid, state)
        todo.extend(children.get(pid, []))
    return found


def _reap_orphans(tree: dict) -> None:
    """Reap exited orphans re-parented to pytest (never a child a Popen waits for: those
    were pytest's children from the start)."""
    me = os.getpid()
    for key, (ppid, state) in tree.items():
        before = _last_parent.get(key)
        if state == "Z" and ppid == me and before is not None and before != me:
            try:
                os.waitpid(key[0], os.WNOHANG)
            except ChildProcessError:
                pass
    _last_parent.clear()
    _last_parent.update((key, ppid) for key, (ppid, _state) in tree.items())


def live_descendants() -> dict[tuple[int, int], tuple[int, str]]:
    tree = descendants()
    _reap_orphans(tree)
    return {key: v for key, v in tree.items() if v[1] != "Z"}


def _kill(pid: int, start: int) -> None:
    """SIGKILL the process `pid` started at `start`, never another that took its pid:
    through a pidfd (which pins the process) once its start time is checked."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return
    except (OSError, AttributeError):      # no pidfd here: check, then signal by pid
        st = _stat(pid)
        if st is not None and st[2] == start:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return
    try:
        st = _stat(pid)
        if st is not None and st[2] == start:
            signal.pidfd_send_signal(fd, signal.SIGKILL)
    except ProcessLookupError:
        pass
    finally:
        os.close(fd)


def pytest_configure(config):
    _become_subreaper()


# The lanes (README): the whole suite in two phases (everything but the real-time flights
# on every core, then those alone), and `pytest -m "not slow"` for everyday work. The
# modules whose every test starts processes, a namespace, Ray or the VM, with their
# markers; tests of other modules that do are marked where they stand.
MODULE_MARKS = {
    "test_analysis_plots": ("slow", "netns"),
    "test_bench": ("slow", "netns", "ray"),
    "test_config_flown": ("slow", "netns"),
    "test_conformance": ("slow", "netns"),
    "test_conformance_broken": ("slow", "netns"),
    "test_controllers": ("slow", "netns"),
    "test_faults": ("slow", "netns"),
    "test_flight_log": ("slow", "netns"),
    "test_fuzz_pair": ("slow", "netns"),
    "test_ground_station": ("slow", "netns"),
    "test_guard": ("slow", "netns"),
    "test_lagfree_flight": ("slow", "netns"),
    "test_lockstep_load": ("slow", "netns"),
    "test_one_summary": ("slow", "netns"),
    "test_one_verdict": ("slow", "netns"),
    "test_sitl_processes": ("slow", "netns"),
    "test_spec_recipes": ("slow", "netns"),
    "test_sweeps": ("slow", "netns", "ray"),
    "test_sweeps_cluster": ("slow", "netns", "ray"),
    "test_sweeps_report": ("ray",),
    "test_user_internals": ("slow", "netns"),
    "test_vcan_vm": ("slow", "vm"),
    "test_wire": ("slow", "netns"),
    "test_wire_edges": ("slow", "netns"),
    "test_world_flights": ("slow", "netns"),
}


# Seconds a module takes (measured, 2 cores, the suite's two workers busy): the longest
# go first, so that `--dist loadfile` hands them out while the short ones fill the gaps at
# the end (longest-processing-time-first); modules not named here come after, in order.
MODULE_SECONDS = {
    "test_vcan_vm": 140, "test_conformance_broken": 175, "test_lockstep_load": 80,
    "test_wire": 75, "test_bench": 65, "test_faults": 65, "test_sweeps": 90,
    "test_ground_station": 65, "test_conformance": 55, "test_flight_log": 55,
    "test_sweeps_cluster": 120, "test_one_summary": 45, "test_flight_inproc": 45,
    "test_fuzz_pair": 30, "test_guard": 26, "test_scenarios": 25, "test_sitl_processes": 25,
    "test_spec_recipes": 16, "test_wire_edges": 15, "test_cli_errors": 15,
    "test_one_verdict": 60, "test_user_internals": 40, "test_settled": 10,
    "test_config_flown": 6, "test_lagfree_flight": 45, "test_world_flights": 70,
    "test_live": 100,
}


def _module_name(module) -> str:
    return module.__name__.rpartition(".")[2]


def _module(item) -> str:
    return _module_name(item.module)


def pytest_collection_modifyitems(config, items):
    for item in items:
        for name in MODULE_MARKS.get(_module(item), ()):
            item.add_marker(name)
    items.sort(key=lambda item: -MODULE_SECONDS.get(_module(item), 0))   # a stable sort


# Ray keeps its token in HOME (~/.ray/auth_token): a local instance makes one there when
# there is none, and every `ray start` and driver reads it. A Ray test gets a HOME of its
# own, empty at its start (no token, whatever ran before it or on this machine), outside
# its tmp_path (a test may hide that folder from a node); a Ray module's module-scoped
# fixtures (a sweep flown once for its tests) get one of the module's.
def _empty_home(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("home"))


def _starts_ray(module) -> bool:
    return "ray" in MODULE_MARKS.get(_module_name(module), ())


@pytest.fixture(scope="module", autouse=True)
def ray_module_home(request, tmp_path_factory):
    if not _starts_ray(request.module):
        yield
        return
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("HOME", _empty_home(tmp_path_factory))
        yield


@pytest.fixture(autouse=True)
def ray_test_home(request, tmp_path_factory, monkeypatch):
    if request.node.get_closest_marker("ray") is not None:
        monkeypatch.setenv("HOME", _empty_home(tmp_path_factory))


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """Before the test's fixtures (a module's flights among them): the real-time gate fails
    a real-time flight of a test without the `realtime` marker (tests/realtime_pace.py)."""
    realtime_pace.running_test_is_marked = item.get_closest_marker("realtime") is not None


# The real-time tests' outcomes, for the suite's closing line: nodeid -> "passed",
# "failed" (its assertions), "error" (its set-up or teardown), "missed_pace" (skipped by
# the real-time gate: the machine missed its pace) or "skipped" (for another reason).
# Of a test's phases, the first that did not pass decides; a skip is never a pass.
_realtime_outcomes: dict[str, str] = {}


def _phase_outcome(report) -> str | None:
    if report.passed:
        return "passed" if report.when == "call" else None
    if report.failed:
        return "failed" if report.when == "call" else "error"
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    return "missed_pace" if realtime_pace.MISSED_PACE in reason else "skipped"


def pytest_runtest_logreport(report):
    if "realtime" not in report.keywords:
        return
    outcome = _phase_outcome(report)
    if outcome is not None and _realtime_outcomes.get(report.nodeid, "passed") == "passed":
        _realtime_outcomes[report.nodeid] = outcome


def realtime_summary_line(outcomes: list[str]) -> str:
    """`real-time tests: 5 judged (4 passed, 1 failed), 2 skipped (2 as the machine missed
    its pace)`, with the errors and the skips for other reasons when there are any."""
    n = {kind: outcomes.count(kind) for kind in
         ("passed", "failed", "error", "missed_pace", "skipped")}
    line = (f"real-time tests: {n['passed'] + n['failed']} judged ({n['passed']} passed, "
            f"{n['failed']} failed)")
    if n["error"]:
        line += f", {n['error']} with an error in set-up or teardown"
    line += f", {n['missed_pace'] + n['skipped']} skipped"
    reasons = []
    if n["missed_pace"]:
        reasons.append(f"{n['missed_pace']} as the machine missed its pace")
    if n["skipped"]:
        reasons.append(f"{n['skipped']} for another reason")
    return line + (f" ({', '.join(reasons)})" if reasons else "")


def pytest_terminal_summary(terminalreporter):
    if _realtime_outcomes:
        terminalreporter.write_line(realtime_summary_line(list(_realtime_outcomes.values())))


@pytest.fixture(autouse=True)
def in_a_scratch_folder(tmp_path, monkeypatch):
    """Runs write their default flight logs (runs/...) under the test's own folder."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(autouse=True)
def no_process_left_behind():
    """A test's own processes (descendants of pytest started during the test) must have
    ended when it ends: they get 5 s, then SIGKILL, and the test fails naming them.
    Processes that were there before (module-scoped fixtures) are not the test's."""
    before = set(live_descendants())
    yield
    deadline = time.monotonic() + LEFT_BEHIND_GRACE_S
    while True:
        left = {key: v for key, v in live_descendants().items() if key not in before}
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    if not left:
        return
    named = [(pid, cmdline(pid)) for pid, _start in sorted(left)]
    for _round in range(5):             # a dying parent may still fork: a few rounds
        for pid, start in left:
            _kill(pid, start)
        time.sleep(0.05)
        left = {key: v for key, v in live_descendants().items() if key not in before}
        if not left:
            break
    pytest.fail(f"processes left behind (SIGKILLed): {named}", pytrace=False)
