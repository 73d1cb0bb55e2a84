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


def test_a_scenario_file_on_the_command_line_is_the_callers_not_the_run_files(tmp_path):
    """`--scenario hop.toml` names a file in the folder the command runs in, however far
    the run file (`--config sub/run.toml`) is; as --vehicle and --gains-file do."""
    scenario = subprocess.run([*CLI, "scenarios", "short_hop"], capture_output=True,
                              text=True, timeout=60).stdout
    (tmp_path / "hop.toml").write_text(scenario)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "run.toml").write_text("seed = 3\n")
    proc = subprocess.run([*CLI, "run", "--config", "sub/run.toml", "--scenario", "hop.toml",
                           "--transport", "inproc", "--quiet", "--no-log", "--summary",
                           "s.json"], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    config = json.loads((tmp_path / "s.json").read_text())["config"]
    assert config["seed"] == 3
    assert config["scenario"]["name"] == "short_hop"
