"""The suite's closing line on the real-time tests (tests/conftest.py,
`pytest_terminal_summary`): how many were judged (passed, failed) and how many skipped, the
real-time gate's skips apart; a skip is never a pass. Checked on a pytest run of its own
over a small generated test file, with this suite's conftest as its plugin."""

import os
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent

GATE_SKIP = '''
import pytest

import realtime_pace as rp

LAGGING = {"wire": {"realtime": {"deadline_miss_pct": 50.0, "deadline_misses": 500},
                    "lockstep": {"ticks": 1000, "missed": 500}}}


class MissedItsPace:                 # the loop beside the flight missed half its ticks
    result = {"cpu": None, "ticks": 1000, "misses": 500, "miss_pct": 50.0,
              "max_late_ms": 9.0}


@pytest.mark.realtime
def test_the_machine_missed_its_pace():
    with rp.skip_if_the_machine_lags(LAGGING, MissedItsPace()):
        assert 0.083 <= 0.08
'''

OUTCOMES = GATE_SKIP + '''

@pytest.fixture
def broken_set_up():
    raise RuntimeError("set-up")


@pytest.fixture
def broken_teardown():
    yield
    raise RuntimeError("teardown")


@pytest.mark.realtime
def test_passes():
    pass


@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_passes_in_each_mode(mode):
    pass


@pytest.mark.realtime
def test_fails():
    assert 0.083 <= 0.08


@pytest.mark.realtime
def test_fails_and_then_its_teardown_too(broken_teardown):
    assert 0.083 <= 0.08


@pytest.mark.realtime
def test_set_up_breaks(broken_set_up):
    pass


@pytest.mark.realtime
def test_skipped_for_another_reason():
    pytest.skip("no private network namespace here")


def test_not_real_time_skipped():
    pytest.skip("not counted")
'''


def run_pytest(folder: Path, *files: str) -> list[str]:
    """A pytest run over `files` in `folder`, with this suite's conftest as a plugin:
    its output's lines."""
    (folder / "pytest.ini").write_text("[pytest]\nmarkers =\n    realtime: paced\n")
    proc = subprocess.run([sys.executable, "-P", "-m", "pytest", "-q", "-p", "conftest",
                           "-p", "no:cacheprovider", *files], cwd=folder,
                          capture_output=True, text=True, timeout=300,
                          env=os.environ | {"PYTHONPATH": str(TESTS)})
    return proc.stdout.splitlines()


def the_line(lines: list[str]) -> str:
    found = [ln for ln in lines if ln.startswith("real-time tests:")]
    assert len(found) == 1, lines
    return found[0]


def test_the_closing_line_counts_judged_and_skipped_real_time_tests_apart(tmp_path):
    (tmp_path / "test_outcomes.py").write_text(OUTCOMES)
    lines = run_pytest(tmp_path, "test_outcomes.py")
    assert the_line(lines) == (
        "real-time tests: 4 judged (2 passed, 2 failed), 1 with an error in set-up or "
        "teardown, 2 skipped (1 as the machine missed its pace, 1 for another reason)")
    # pytest's own count closes the output, after the line, and counts every test
    assert lines.index(the_line(lines)) < len(lines) - 1
    assert lines[-1].startswith("2 failed, 3 passed, 3 skipped, 2 errors in"), lines[-1]


def test_only_the_gates_skips_say_the_machine_and_a_run_without_real_time_tests_says_nothing(
        tmp_path):
    (tmp_path / "test_only_the_gate.py").write_text(GATE_SKIP)
    lines = run_pytest(tmp_path, "test_only_the_gate.py")
    assert the_line(lines) == ("real-time tests: 0 judged (0 passed, 0 failed), 1 skipped "
                               "(1 as the machine missed its pace)")
    (tmp_path / "test_outcomes.py").write_text(OUTCOMES)
    lines = run_pytest(tmp_path, "test_outcomes.py", "-m", "not realtime")
    assert not [ln for ln in lines if ln.startswith("real-time tests:")], lines
