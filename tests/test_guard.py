"""The suite's guard (conftest.py, `no_process_left_behind`) ends and checks only what a test
started itself, and never touches anything else on the machine.

The outer test plays "another checkout": it runs an inner pytest (a copy of conftest.py and
three tests) as a subprocess and, while the inner suite runs, a foreign `quadarm-sitl run`
beside it that the inner suite did not start. The inner guard must kill and report what
its own test left behind (a child, and an orphan from inside an `unshare -rn` namespace
re-parented to the inner pytest), let its clean test pass, and leave the foreign flight,
whose command line holds `quadarm_sitl.cli`, untouched: it flies to the end, exit 0.
(The guard of before, which matched command lines, SIGKILLed that flight.)
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from netns import have_netns

CONFTEST = Path(__file__).with_name("conftest.py")
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]

INNER_TESTS = r'''
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]


def _stat(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()         # state, ppid, pgrp, ...
    except OSError:
        return None


def _cmdline(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def _group(pgid):
    """pid -> command line of the live processes of a group (read, never signalled). A
    process with no command line is on its way out (its memory already gone): not live."""
    out = {}
    for entry in Path("/proc").iterdir():
        st = _stat(entry.name) if entry.name.isdigit() else None
        if st is not None and int(st[2]) == pgid and st[0] != "Z":
            cmd = _cmdline(entry.name)
            if cmd:
                out[entry.name] = cmd
    return out


def test_1_a_foreign_flight_starts_during_this_test():
    (HERE / "ready").touch()
    end = time.monotonic() + 120
    while not (HERE / "foreign.json").exists():
        assert time.monotonic() < end, "no foreign flight"
        time.sleep(0.05)
    foreign = json.loads((HERE / "foreign.json").read_text())
    while True:
        group = _group(foreign["pgid"])
        if len(group) >= foreign["processes"]:                      # its pair is up,
            time.sleep(0.2)
            if _group(foreign["pgid"]) == group:   # each past its exec (a child caught
                break                              # between fork and exec has its parent's
        assert time.monotonic() < end, "the foreign flight did not come up"   # command)
        time.sleep(0.05)
    (HERE / "foreign_seen.json").write_text(json.dumps(group))


def test_2_a_run_that_ends_passes():
    # first: which of the foreign flight's processes outlived the last test's guard
    seen = json.loads((HERE / "foreign_seen.json").read_text())
    alive = [pid for pid, cmd in seen.items()
             if (_stat(pid) or ["Z"])[0] != "Z" and _cmdline(pid) == cmd]
    (HERE / "foreign_alive_after_guard.json").write_text(json.dumps(alive))
    proc = subprocess.run([*CLI, "run", "--transport", "inproc", "--scenario",
                           "builtin:short_hop", "--no-log", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_3_leaves_a_child_and_an_orphan_behind():
    child = subprocess.Popen(["sleep", "60"])
    ns = ["unshare", "-rn"] if shutil.which("unshare") and HAVE_NETNS else []
    orphan = subprocess.run([*ns, "sh", "-c", "sleep 61 </dev/null >/dev/null 2>&1 & echo $!"],
                            capture_output=True, text=True, check=True, timeout=30)
    (HERE / "left.json").write_text(json.dumps([child.pid, int(orphan.stdout)]))
'''


def _stat(pid: int):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def _mine(pid: int) -> bool:
    """Is `pid` a descendant of this pytest (so that this test may signal it)?"""
    for _ in range(64):
        st = _stat(pid)
        if st is None:
            return False
        pid = int(st[1])
        if pid == os.getpid():
            return True
        if pid <= 1:
            return False
    return False


def _wait_for(path: Path, proc: subprocess.Popen, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, f"the inner suite ended early:\n{proc.communicate()[0]}"
        assert time.monotonic() < end, f"no {path.name} within {timeout_s} s"
        time.sleep(0.05)


def test_the_guard_ends_only_its_own_processes_and_never_a_foreign_flight(tmp_path):
    inner = tmp_path / "inner"
    inner.mkdir()
    shutil.copy(CONFTEST, inner / "conftest.py")
    shutil.copy(CONFTEST.with_name("realtime_pace.py"), inner)   # the conftest imports it
    wire = have_netns()
    (inner / "test_inner.py").write_text(f"HAVE_NETNS = {wire}\n" + INNER_TESTS)
    suite = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                              "--basetemp", str(tmp_path / "inner_tmp"), "test_inner.py"],
                             cwd=inner, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True, start_new_session=True)
    foreign = None
    try:
        # the foreign flight starts while the inner suite's first test runs
        _wait_for(inner / "ready", suite, 120)
        argv = [] if wire else ["--transport", "inproc"]
        with open(tmp_path / "foreign.out", "w") as out:
            foreign = subprocess.Popen([*CLI, "run", "--scenario", "builtin:paper_helix",
                                        "--no-log", "--quiet", "--summary",
                                        str(tmp_path / "foreign.json"), *argv],
                                       stdout=out, stderr=subprocess.STDOUT,
                                       start_new_session=True)
        # run, unshare (the inner run), simulator, controller; in process: one
        (inner / "foreign.json").write_text(json.dumps({"pgid": foreign.pid,
                                                        "processes": 4 if wire else 1}))
        report, _ = suite.communicate(timeout=600)
        foreign_rc = foreign.wait(600)
    finally:
        for proc in (suite, foreign):
            if proc is not None and proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)      # our own groups only
                proc.wait(30)

    # the inner suite: the tests passed; the guard failed the one that left two processes
    left = json.loads((inner / "left.json").read_text())
    try:
        assert suite.returncode == 1, report
        assert "3 passed, 1 error" in report, report
        assert "ERROR at teardown of test_3_leaves_a_child_and_an_orphan_behind" in report
        assert "processes left behind" in report, report
        for pid, cmd in zip(left, ("sleep 60", "sleep 61")):
            assert f"({pid}, '{cmd}')" in report, (pid, report)
            assert not _alive(pid), f"{cmd} ({pid}) survived the inner guard"
    finally:
        for pid in left:
            if _alive(pid) and _mine(pid):           # the inner guard missed it: end it here
                os.kill(pid, signal.SIGKILL)

    # the foreign flight: up during the inner suite, alive after the guard of the test it
    # started in, and flown to the end undisturbed
    seen = json.loads((inner / "foreign_seen.json").read_text())
    assert all("quadarm_sitl.cli" in cmd for cmd in seen.values() if "python" in cmd), seen
    assert any("quadarm_sitl.cli" in cmd for cmd in seen.values()), seen
    alive = json.loads((inner / "foreign_alive_after_guard.json").read_text())
    assert sorted(alive) == sorted(seen), (seen, alive)
    assert foreign_rc == 0, (tmp_path / "foreign.out").read_text()
    s = json.loads((tmp_path / "foreign.json").read_text())
    assert s["stable"] and s["sim_time_s"] == pytest.approx(36.0) and not s.get("interrupted")
    if wire:
        assert s["wire"]["lockstep"]["ticks"] == 9000
    assert "STABLE" in (tmp_path / "foreign.out").read_text()
