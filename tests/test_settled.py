"""Stable is not settled: a flight that crosses no divergence limit but
ends outside the run's [settled] band (its final EE errors) says so in the summary, the
banner, the exit status (5) and the sweep report; `analyze` recomputes it from the log.
And where a sweep fails: the report's table of the flights that went wrong, and
the stability figure's axes."""

import json
import subprocess
import sys

import pytest

from quadarm_sim.tomlcheck import ConfigError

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
    text = "\n".join(header(sweep, rows, len(sweep.flights())))
    assert "- stable: 2\n- of the stable, settled: 1, not settled: 1" in text
    assert "| `b` | `seed` = None | not settled | n/a | final EE error 300.0 mm, 10.0 mrad |" \
        in text


def test_where_it_fails_and_the_stability_figure_pools_the_seeds(tmp_path):
    """The report lists each diverged, failed or unsettled flight with its swept values,
    when and why; the stability figure is over the two axes other than
    the seed unless the sweep file names them."""
    from quadarm_sitl.sweeps.report import stability_axes, where_it_fails, _swept
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text('[sweep]\nname = "s"\n[base]\nscenario = "builtin:short_hop"\n'
                          '[axes]\nseed = [1, 2]\n"gains.attitude.kp" = [30.0, 50.0]\n'
                          '"gains.position.kp" = [2.0, 4.0]\n')
    sweep = load_sweep(sweep_file)
    rows = [{"flight": "d", "seed": 2, "gains.attitude.kp": 50.0, "gains.position.kp": 4.0,
             "stable": False, "diverged_at_s": 2.5, "divergence_reason": "EE position error "
             "0.512 m > 0.5 m"},
            {"flight": "f", "seed": 1, "gains.attitude.kp": 30.0, "gains.position.kp": 2.0,
             "error": "the flight's process died"},
            {"flight": "ok", "seed": 1, "gains.attitude.kp": 30.0, "gains.position.kp": 4.0,
             "stable": True, "settled": True}]
    text = "\n".join(where_it_fails(sweep, rows))
    assert ("| `d` | `seed` = 2, `gains.attitude.kp` = 50.0, `gains.position.kp` = 4.0 | "
            "diverged | 2.5 | EE position error 0.512 m > 0.5 m |") in text
    assert "| `f` | `seed` = 1," in text and "| failed | n/a | the flight's process died |" in text
    assert "`ok`" not in text
    pair = stability_axes(sweep, _swept(sweep, rows))
    assert [k for k, _v in pair] == ["gains.attitude.kp", "gains.position.kp"]
    sweep_file.write_text(sweep_file.read_text().replace(
        'name = "s"', 'name = "s"\nstability_axes = ["seed", "gains.position.kp"]'))
    named = load_sweep(sweep_file)
    assert [k for k, _v in stability_axes(named, _swept(named, rows))] == \
        ["seed", "gains.position.kp"]
    sweep_file.write_text(sweep_file.read_text().replace('"seed", "gains.position.kp"',
                                                         '"sed", "gains.position.kp"'))
    with pytest.raises(ConfigError, match=r"sweep\.stability_axes: must be two of the axes"):
        load_sweep(sweep_file)
