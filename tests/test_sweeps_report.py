"""The sweep report (quadarm_sitl.sweeps.report): a real small sweep flown by the CLI on a
local Ray instance, its report checked against the table it wrote (results.csv); and
write_report on tables with no flights, failed flights and missing numbers."""

from __future__ import annotations

import csv
import math
import re
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import unquote

import pytest
from netns import in_netns

from quadarm_sitl.sweeps.report import write_report
from quadarm_sitl.sweeps.spec import load_sweep

from conftest import live_descendants

# Ray's local instance in a private network namespace: nothing it opens leaves the test.
CLI = in_netns([sys.executable, "-m", "quadarm_sitl.cli"])
PNG = b"\x89PNG\r\n\x1a\n"
# short_hop with a tight divergence bound: attitude kp 3 drifts past 0.1 m (diverged),
# kp 30 keeps the EE within ~50 mm (stable); three seeds each
SWEEP = """\
[sweep]
name = "report-test"
transport = "inproc"
stability_axes = ["gains.attitude.kp", "seed"]   # (without: the seeds pooled, one axis left)

[base]
scenario = "builtin:short_hop"

[base.divergence]
ee_pos_err_m = 0.1

[axes]
seed = {range = [1, 3]}
gains.attitude.kp = [3.0, 30.0]
"""
N_FLIGHTS = 6


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """(out folder, report text, CSV rows) of the sweep above, flown by the CLI."""
    root = tmp_path_factory.mktemp("sweep")
    (root / "sweep.toml").write_text(SWEEP)
    out = root / "out"
    before = set(live_descendants())
    proc = subprocess.run([*CLI, "sweep", str(root / "sweep.toml"), "--out", str(out),
                           "--quiet"], capture_output=True, text=True, timeout=300,
                          cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (root / "stdout.txt").write_text(proc.stdout)        # what the command printed
    deadline = time.monotonic() + 10       # Ray's own processes end with the command
    while set(live_descendants()) - before and time.monotonic() < deadline:
        time.sleep(0.2)
    with (out / "results.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    return out, (out / "report.md").read_text(), table


def _status(row: dict) -> str:
    if row.get("error"):
        return "failed"
    return "stable" if row["stable"] == "True" else "diverged"


def _count(report: str, what: str) -> int:
    m = re.search(rf"^- {what}: (\d+)$", report, re.M)
    assert m, f"no '{what}' count in the report:\n{report}"
    return int(m.group(1))


def _figures(report: str) -> list[str]:
    return [unquote(link) for link in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", report)]


def test_report_counts_match_the_table(flown):
    _out, report, table = flown
    assert "# Sweep report: report-test" in report
    assert re.search(rf"flights in the table: {len(table)} of {N_FLIGHTS}$", report, re.M)
    assert len(table) == N_FLIGHTS
    statuses = [_status(r) for r in table]
    for what in ("stable", "diverged", "failed"):
        assert _count(report, what) == statuses.count(what), what
    # the sweep is meant to hold both, or the checks below say little
    assert statuses.count("stable") >= 1 and statuses.count("diverged") >= 1, statuses


def test_the_commands_last_line_counts_as_the_report_does(flown):
    out, report, table = flown
    printed = (out.parent / "stdout.txt").read_text().splitlines()
    statuses = [_status(r) for r in table]
    settled = sum(s == "stable" and r["settled"] == "True" for s, r in zip(statuses, table))
    assert printed[0] == (f"{len(table)} of {N_FLIGHTS} flights: {statuses.count('stable')} "
                          f"stable ({settled} settled, {statuses.count('stable') - settled} not "
                          f"settled), {statuses.count('diverged')} diverged, "
                          f"{statuses.count('failed')} failed")
    assert re.search(rf"^- of the stable, settled: {settled}, not settled: "
                     rf"{statuses.count('stable') - settled}$", report, re.M)


def test_divergence_reasons_are_counted(flown):
    _out, report, table = flown
    section = report.split("## Divergence reasons", 1)[1].split("\n## ", 1)[0]
    counts = [int(n) for n in re.findall(r"^- (\d+) x ", section, re.M)]
    assert sum(counts) == sum(_status(r) == "diverged" for r in table)
    # the measured value is dropped, so that alike reasons group into one line
    assert "EE position error > 0.1 m" in section


def test_every_linked_figure_is_a_png(flown):
    out, report, _table = flown
    names = _figures(report)
    assert names, report
    for name in names:
        assert not Path(name).is_absolute()
        path = out / name
        assert path.is_file(), name
        assert path.read_bytes()[:8] == PNG, name
    # one histogram figure, one per swept axis, and the stability region (the two named)
    assert "sweep_error_hist.png" in names
    assert "sweep_axis_seed.png" in names
    assert "sweep_axis_gains.attitude.kp.png" in names
    assert "sweep_stability.png" in names
    assert report.count("How to read:") == len(names)


def test_worst_flight_is_the_largest_peak_error_of_the_stable_ones(flown):
    _out, report, table = flown
    stable = [r for r in table if _status(r) == "stable"]
    worst = max(stable, key=lambda r: float(r["ee_pos_err_max_m"]))
    line = next(ln for ln in report.splitlines() if ln.startswith("| EE position error, peak"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[-1] == f"`{worst['flight']}`"
    peak_mm = max(float(r["ee_pos_err_max_m"]) for r in stable) * 1e3
    assert math.isclose(float(cells[5]), peak_mm, rel_tol=5e-3)     # the max column
    # the diverged flights (larger errors) are not in the statistics
    assert max(float(r["ee_pos_err_max_m"]) for r in table) * 1e3 > peak_mm
    # and it can be re-flown from the folder the report names
    assert (_out / "flights" / worst["flight"] / "run.toml").is_file()


# -- write_report alone ---------------------------------------------------------------------
@pytest.fixture
def sweep(tmp_path):
    path = tmp_path / "unit.toml"
    path.write_text('[sweep]\nname = "unit"\n[base]\nscenario = "builtin:short_hop"\n'
                    '[axes]\nseed = [1, 2]\nconditions = ["paper", "ideal"]\n')
    return load_sweep(path)


def test_the_outcome_line_counts_the_unsettled_among_the_stable():
    from quadarm_sitl.sweeps.report import outcome_line
    settled = {"stable": True, "settled": True}
    table = [dict(settled, flight=str(i)) for i in range(4)] + [
        {"flight": "4", "stable": True, "settled": False},
        {"flight": "5", "stable": "True", "settled": "False"},          # as results.csv has it
        {"flight": "6", "stable": False, "divergence_reason": "EE position error"},
        {"flight": "7", "stable": False, "error": "RuntimeError: boom"}]
    assert outcome_line(table[:6], 6) == ("6 of 6 flights: 6 stable (4 settled, 2 not "
                                          "settled), 0 diverged, 0 failed")
    assert outcome_line(table, 9) == ("8 of 9 flights: 6 stable (4 settled, 2 not settled), "
                                      "1 diverged, 1 failed")


def test_empty_table(sweep, tmp_path):
    path = write_report(sweep, [], tmp_path / "out", len(sweep.flights()))
    report = path.read_text()
    assert path == tmp_path / "out" / "report.md"
    assert re.search(r"flights in the table: 0 of 4$", report, re.M)
    for what in ("stable", "diverged", "failed"):
        assert _count(report, what) == 0
    assert "No flights in the table" in report
    assert _figures(report) == []


def test_failed_and_missing_values(sweep, tmp_path):
    fail = {"stable": False, "error": "RuntimeError: boom",
            "divergence_reason": "the flight failed: RuntimeError: boom"}
    table = [
        {"flight": "aaa", "seed": 1, "conditions": "paper", **fail},
        {"flight": "bbb", "seed": 2, "conditions": "paper", "stable": True,
         "ee_pos_err_max_m": 0.02, "ee_rot_err_max_rad": None,
         "ee_pos_err_final_m": float("nan"), "ee_rot_err_final_rad": 0.01,
         "rotor_thrust_min_n": 1.0, "rotor_thrust_max_n": 9.0,
         "rotor_saturated_s": [0.0, 0.1, 0.0, 0.0]},
        {"flight": "ccc", "seed": 1, "conditions": "ideal", "stable": False,
         "ee_pos_err_max_m": 0.6, "divergence_reason": "EE position error 0.612 m > 0.5 m",
         "diverged_at_s": 1.2},
        {"flight": "ddd", "seed": 2, "conditions": "ideal", "stable": False,
         "ee_pos_err_max_m": float("nan"),
         "divergence_reason": "EE position error 0.501 m > 0.5 m"},
    ]
    out = tmp_path / "out"
    report = write_report(sweep, table, out, len(sweep.flights())).read_text()
    assert re.search(r"flights in the table: 4 of 4$", report, re.M)
    assert (_count(report, "stable"), _count(report, "diverged"), _count(report, "failed")) \
        == (1, 2, 1)
    assert "- 2 x EE position error > 0.5 m" in report
    assert "- 1 x RuntimeError: boom (e.g. `aaa`)" in report
    line = next(ln for ln in report.splitlines() if ln.startswith("| EE position error, peak"))
    assert "`bbb`" in line and "| 20 |" in line
    assert not any(ln.startswith("| EE orientation error, peak") for ln in report.splitlines())
    names = _figures(report)
    assert {"sweep_error_hist.png", "sweep_axis_seed.png", "sweep_axis_conditions.png"} \
        <= set(names)
    assert "sweep_stability.png" not in names      # seeds pooled: one axis left, no region
    for name in names:
        assert (out / name).read_bytes()[:8] == PNG


def test_no_stable_flight(sweep, tmp_path):
    table = [{"flight": "x1", "seed": 1, "conditions": "paper", "stable": False,
              "error": "Ray: WorkerCrashedError", "divergence_reason": "failed"}]
    report = write_report(sweep, table, tmp_path, len(sweep.flights())).read_text()
    assert "No stable flights" in report
    assert _count(report, "failed") == 1
    # one value per axis: no axis figure, no stability region
    assert _figures(report) == ["sweep_error_hist.png"]


def _drawn_figures(monkeypatch) -> dict[str, object]:
    """The sweep report's figures as drawn, by file name (saved, then kept)."""
    from quadarm_sitl.sweeps import report as sweep_report
    figs = {}
    real = sweep_report._finish

    def finish(fig, path):
        figs[path.name] = fig
        return real(fig, path)
    monkeypatch.setattr(sweep_report, "_finish", finish)
    return figs


def test_the_axis_figures_name_their_axis_and_its_unit(tmp_path, monkeypatch):
    path = tmp_path / "labels.toml"
    path.write_text('[sweep]\nname = "labels"\ntransport = "wire"\n'
                    'stability_axes = ["gains.attitude.kp", "faults.udp.delay_s"]\n'
                    '[base]\nscenario = "builtin:helix_in_wind"\n[axes]\nseed = [1, 2]\n'
                    '"gains.attitude.kp" = [20.0, 30.0]\n"faults.udp.delay_s" = [0.0, 0.01]\n'
                    '"scenario.wind.mean_world_m_s.0" = [1.0, 3.0]\n')
    sweep = load_sweep(path)
    table = [{"flight": f.id, **f.values, "stable": True, "settled": True,
              "ee_pos_err_max_m": 0.05 + 0.01 * i, "ee_rot_err_max_rad": 0.04}
             for i, f in enumerate(sweep.flights())]
    figs = _drawn_figures(monkeypatch)
    write_report(sweep, table, tmp_path / "out", len(table))
    expected = {"seed": "seed", "gains.attitude.kp": "gain attitude kp [1/s²]",
                "faults.udp.delay_s": "fault UDP delay [s]",
                "scenario.wind.mean_world_m_s.0": "scenario wind mean world[0] [m/s]"}
    for key, label in expected.items():
        axes = figs[f"sweep_axis_{key}.png"].axes
        assert [ax.get_xlabel() for ax in axes] == [label, label], key
    (ax, _colorbar) = figs["sweep_stability.png"].axes
    assert (ax.get_xlabel(), ax.get_ylabel()) == (expected["gains.attitude.kp"],
                                                  expected["faults.udp.delay_s"])


def _reason(report: str) -> str:
    return next(line for line in report.splitlines() if line.startswith("No stability region"))


def test_a_report_without_a_stability_figure_says_why(sweep, tmp_path):
    rows = [{"flight": f.id, **f.values, "stable": True, "settled": True,
             "ee_pos_err_max_m": 0.05, "ee_rot_err_max_rad": 0.04} for f in sweep.flights()]
    report = write_report(sweep, rows, tmp_path / "a", len(rows)).read_text()
    assert "sweep_stability.png" not in _figures(report)
    assert _reason(report) == ("No stability region: it needs two swept axes besides `seed` "
                               "(the seeds are pooled), and the table has one: `conditions` "
                               "(`stability_axes` in the sweep file can name `seed` as one).")
    paper = [r for r in rows if r["conditions"] == "paper"]           # one value left
    named = load_sweep(_with_stability_axes(sweep, tmp_path))
    report = write_report(named, paper, tmp_path / "b", len(rows)).read_text()
    assert _reason(report) == ("No stability region: the sweep file's `stability_axes` names "
                               "`conditions` and `seed`, and `conditions` has one value in "
                               "the table.")
    both = write_report(named, rows, tmp_path / "c", len(rows)).read_text()
    assert "sweep_stability.png" in _figures(both) and "No stability region" not in both


def _with_stability_axes(sweep, tmp_path: Path) -> Path:
    path = tmp_path / "named.toml"
    path.write_text(Path(sweep.source).read_text().replace(
        'name = "unit"', 'name = "unit"\nstability_axes = ["conditions", "seed"]'))
    return path
