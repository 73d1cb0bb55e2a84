"""`--quiet` (run, analyze): no progress bar, and on stdout the verdict line alone, the
files asked for still written and the errors still on stderr; without it the whole
summary. Real in-process flights of the smoke hop, and the analysis of one's log."""

from __future__ import annotations

import json
import subprocess
import sys

from quadarm_sitl.flight.summary import format_summary, format_verdict

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
HOP = ["--transport", "inproc", "--scenario", "builtin:short_hop"]


def _cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def test_quiet_prints_the_verdict_line_alone(tmp_path):
    quiet = _cli("run", *HOP, "--quiet", "--log", tmp_path / "q.mcap",
                 "--summary", tmp_path / "q.json")
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    summary = json.loads((tmp_path / "q.json").read_text())
    assert quiet.stdout == format_verdict(summary) + "\n"
    assert quiet.stdout.startswith("quadarm-sitl: short_hop, gains default, conditions paper, "
                                   "seed 1: STABLE, SETTLED: flew 4.00 s")
    loud = _cli("run", *HOP, "--no-log", "--summary", tmp_path / "loud.json")
    assert loud.returncode == 0
    printed = format_summary(json.loads((tmp_path / "loud.json").read_text()))
    assert loud.stdout.startswith(printed + "\n  summary written to ")
    assert "EE position error" in printed
    analysed = _cli("analyze", tmp_path / "q.mcap", "--out", tmp_path / "a", "--quiet")
    assert analysed.returncode == 0 and analysed.stderr == "", analysed.stderr
    assert analysed.stdout == format_verdict(summary) + "\n"
    assert (tmp_path / "a" / "report.md").is_file() and (tmp_path / "a" / "summary.json").is_file()


def test_quiet_keeps_the_errors():
    proc = _cli("run", *HOP, "--quiet", "--no-log", "--seed", "x")
    assert proc.returncode == 2 and proc.stdout == "" and "--seed" in proc.stderr


def test_the_help_says_what_quiet_keeps():
    for command in ("run", "analyze"):
        text = " ".join(_cli(command, "--help").stdout.split())
        assert "on stdout the verdict line alone" in text, command
        assert "errors and warnings still on stderr" in text, command
