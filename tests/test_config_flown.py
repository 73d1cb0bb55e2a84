"""The configuration that flies is the one recorded: the command line's wire options
(--instance, --no-telemetry) are applied when the configuration loads, so the summary's
config (and the log's) says what flew."""

import json
import subprocess
import sys

from netns import have_netns
import pytest

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]


@pytest.mark.skipif(not have_netns(), reason="no private network namespace here")
def test_instance_and_no_telemetry_are_in_the_summary(tmp_path):
    summary = tmp_path / "s.json"
    proc = subprocess.run([*CLI, "run", "--scenario", "builtin:short_hop", "--instance", "1",
                           "--no-telemetry", "--quiet", "--no-log", "--summary", str(summary)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    wire = json.loads(summary.read_text())["config"]["wire"]
    assert wire["instance"] == 1 and wire["telemetry"] is False
    assert wire["sim_port"] == 14610 and wire["controller_port"] == 14611
