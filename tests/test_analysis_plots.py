"""Post-flight plots and report from real flight logs: a short in-process flight, the same
flight over the wire (two processes, MAVLink and the CAN joint bus), a diverged Table II
run, and logs cut in half as a killed recorder would leave them."""

import re
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import pytest

from netns import have_netns
from quadarm_sitl.analysis.plots import write_plots
from quadarm_sitl.analysis.recompute import recompute_summary
from quadarm_sitl.analysis.report import write_report
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog, read_log

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = {"fig4_path3d.png", "fig5_clik_errors.png", "fig6_ee_position.png",
           "fig6_ee_orientation.png", "fig7_tracking_errors.png", "fig8_rotor_thrusts.png",
           "fig9_joint_torques.png", "fig10_inertia_norm.png"}
WIRE = "wire_health.png"
RUNS = {  # name -> extra argv; the flights run side by side in one fixture
    "inproc": ["--transport", "inproc", "--scenario", "builtin:short_hop"],
    "wire": ["--transport", "wire", "--scenario", "builtin:short_hop"],
    "table2": ["--transport", "inproc", "--gains", "table2"],   # diverges at ~4.5 s
}
HAVE_NETNS = have_netns()
needs_netns = pytest.mark.skipif(not HAVE_NETNS, reason="the wire run needs a private "
                                 "network namespace (unshare -rn)")


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("logs")
    procs = {}
    for name, argv in RUNS.items():
        if name == "wire" and not HAVE_NETNS:
            continue
        procs[name] = subprocess.Popen(
            [sys.executable, "-m", "quadarm_sitl.cli", "run", *argv, "--quiet",
             "--log", str(tmp / f"{name}.mcap")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=180)
        assert proc.returncode == (1 if name == "table2" else 0), f"{name}:\n{out}\n{err}"
    paths = {name: tmp / f"{name}.mcap" for name in procs}
    for name in list(paths):                       # a killed recorder: the first half only
        data = paths[name].read_bytes()
        half = tmp / f"{name}_half.mcap"
        half.write_bytes(data[:len(data) // 2])
        paths[f"{name}_half"] = half
    return paths


@pytest.fixture(scope="module")
def analysed(logs, tmp_path_factory):
    """name -> (log, plots, report path), each log analysed once, on first use."""
    cache = {}

    def get(name: str):
        if name not in cache:
            log = read_log(logs[name])
            out = tmp_path_factory.mktemp(f"analysis_{name}")
            plots = write_plots(log, out)
            cache[name] = (log, plots, write_report(log, recompute_summary(log), plots, out))
        return cache[name]
    return get


def _assert_valid_png(path: Path) -> None:
    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_MAGIC, f"{path.name}: not a PNG"
    image = mpimg.imread(path)
    assert image.ndim == 3 and image.shape[0] > 0 and image.shape[1] > 0, path.name


def _links(report: Path) -> list[str]:
    return re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", report.read_text())


@pytest.mark.parametrize("name", ["inproc", pytest.param("wire", marks=needs_netns),
                                  "table2"])
def test_every_figure_is_written_as_a_readable_png(analysed, name):
    log, plots, _report = analysed(name)
    expected = FIGURES | ({WIRE} if name == "wire" else set())
    assert {p.name for p in plots} == expected
    for p in plots:
        _assert_valid_png(p)
    if name == "wire":
        assert log.topic(T.CAN_JOINT_BUS) and log.topic(T.MAVLINK_CONTROLLER_TO_SIM)


@pytest.mark.parametrize("name", ["inproc", pytest.param("wire", marks=needs_netns)])
def test_report_has_the_paper_table_and_links_every_plot(analysed, name):
    log, plots, report = analysed(name)
    text = report.read_text()
    assert report.name == "report.md" and log.complete
    assert "## Our numbers beside the paper's" in text
    assert "| Fig. | quantity | paper | this run | ratio |" in text
    for paper in ("~3e-3 m", "~9e-3 rad", "~4e-2 m", "~4e-2 rad", "roughly -30 to 40 N",
                  "~1e-2 N m", "~2e-3 N m", "nearly equal"):
        assert paper in text, paper
    assert "fully actuated" in text and "docs/gains.md" in text
    assert "## Summary metrics" in text and "`ee_pos_err_max_m`" in text
    assert "short_hop" in text and "cut short" not in text
    links = _links(report)
    assert sorted(links) == sorted(p.name for p in plots)     # relative, one per plot
    for link in links:
        assert (report.parent / link).is_file()
    assert ("## Wire health" in text) == (name == "wire")
    if name == "wire":
        assert "`/can/joint_bus`" in text and "HIL_ACTUATOR_CONTROLS" in text


def test_diverged_run_is_plotted_and_reported_as_diverged(analysed):
    log, plots, report = analysed("table2")
    text = report.read_text()
    assert "**diverged** at" in text and "table2" in text
    assert "not a steady state" in text
    assert len(_links(report)) == len(plots) == len(FIGURES)
    assert log.topic(T.TRUTH)[-1][1]["t_s"] < 10.0          # a short time axis


@pytest.mark.parametrize("name", ["inproc", pytest.param("wire", marks=needs_netns)])
def test_log_cut_in_half_still_gives_plots_and_a_report_saying_so(analysed, name):
    full_log, _plots, _report = analysed(name)
    log, plots, report = analysed(f"{name}_half")
    assert not log.complete
    assert 0 < len(log.topic(T.TRUTH)) < len(full_log.topic(T.TRUTH))
    expected = FIGURES | ({WIRE} if name == "wire" else set())
    assert {p.name for p in plots} == expected
    for p in plots:
        _assert_valid_png(p)
    text = report.read_text()
    assert "cut short" in text
    assert "| Fig. | quantity | paper | this run | ratio |" in text
    assert sorted(_links(report)) == sorted(p.name for p in plots)


def test_a_missing_topic_skips_its_figures_only(analysed, tmp_path):
    log, _plots, _report = analysed("inproc")
    without = FlightLog(log.path, log.complete, dict(log.metadata),
                        {k: v for k, v in log.messages.items()
                         if k != T.INTERNALS})
    plots = write_plots(without, tmp_path)
    assert {p.name for p in plots} == FIGURES - {"fig5_clik_errors.png",
                                                 "fig10_inertia_norm.png"}
    empty = FlightLog(log.path, False, {}, {})
    assert write_plots(empty, tmp_path / "empty") == []
    report = write_report(empty, {}, [], tmp_path / "empty")
    assert "cut short" in report.read_text()
