"""Stable is not settled: a flight that crosses no divergence limit but ends outside the
run's [settled] band (its final EE errors) says so in the summary, the banner, the exit
status (5) and the sweep report; `analyze` recomputes it from the log."""

import json
import subprocess
import sys

from quadarm_sitl.exits import EXIT_UNSETTLED
from quadarm_sitl.sweeps.report import header
from quadarm_sitl.sweeps.spec import load_sweep

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
RUN = '''scenario = "builtin:short_hop"
[settled]
ee_pos_err_m = {band}
'''


def fly(tmp_path, band):
    run = tmp_path / f"run_{band}.toml"
    run.write_text(RUN.format(band=band))
    summary, log = tmp_path / f"{band}.json", tmp_path / f"{band}.mcap"
    proc = subprocess.run([*CLI, "run", "--transport", "inproc", "--config", str(run),
                           "--quiet", "--log", str(log), "--summary", str(summary)],
                          capture_output=True, text=True, timeout=300)
    return proc, json.loads(summary.read_text()), log


def test_a_flight_outside_the_band_is_stable_not_settled(tmp_path):
    proc, s, log = fly(tmp_path, 0.01)          # short_hop ends ~24 mm off on average
    assert proc.returncode == EXIT_UNSETTLED, proc.stdout + proc.stderr
    assert s["stable"] is True and s["settled"] is False
    assert s["ee_pos_err_final_m"] > 0.01 and s["config"]["settled"]["ee_pos_err_m"] == 0.01
    assert "STABLE, NOT SETTLED" in proc.stdout and "the settled band 10 mm" in proc.stdout
    out = tmp_path / "analysis"
    subprocess.run([*CLI, "analyze", str(log), "--out", str(out), "--quiet"], check=True,
                   capture_output=True, timeout=300)
    assert json.loads((out / "summary.json").read_text())["settled"] is False


def test_within_the_band_it_is_settled(tmp_path):
    proc, s, _log = fly(tmp_path, 0.1)
    assert proc.returncode == 0 and s["stable"] and s["settled"]
    assert "STABLE, SETTLED" in proc.stdout


def test_the_sweep_report_counts_and_lists_the_unsettled(tmp_path):
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text('[sweep]\nname = "s"\n[base]\nscenario = "builtin:short_hop"\n'
                          '[axes]\nseed = [1, 2, 3]\n')
    sweep = load_sweep(sweep_file)
    rows = [{"flight": "a", "stable": True, "settled": True},
            {"flight": "b", "stable": True, "settled": False, "ee_pos_err_final_m": 0.3,
             "ee_rot_err_final_rad": 0.01},
            {"flight": "c", "stable": False, "divergence_reason": "EE position error"}]
    text = "\n".join(header(sweep, rows))
    assert "- stable: 2 (settled: 1, not settled: 1)" in text
    assert "- `b`: final EE error 300.0 mm, 10.0 mrad" in text
