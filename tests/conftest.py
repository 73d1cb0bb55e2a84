"""Suite-wide guard: no test may leave a quadarm-sitl process behind."""

import os
import signal
import time
from pathlib import Path

import pytest


def _quadarm_processes() -> list[tuple[int, str]]:
    found = []
    me = os.getpid()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == me:
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if ("quadarm_sitl.cli" in cmd or "quadarm-sitl " in cmd or "netns_jobs.py" in cmd) \
                and state != "Z":
            found.append((int(entry.name), cmd.strip()))
    return found


@pytest.fixture(autouse=True)
def in_a_scratch_folder(tmp_path, monkeypatch):
    """Runs write their default flight logs (runs/...) under the test's own folder."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(autouse=True)
def no_process_left_behind():
    before = {pid for pid, _ in _quadarm_processes()}
    yield
    deadline = time.monotonic() + 5.0
    while True:
        left = [(pid, cmd) for pid, cmd in _quadarm_processes() if pid not in before]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    for pid, _ in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"processes left behind: {left}"
