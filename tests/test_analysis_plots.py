"""Post-flight plots and report from real flight logs: a short in-process flight, the same
flight over the wire (two processes, MAVLink and the CAN joint bus), a diverged Table II
run, logs cut in half as a killed recorder would leave them, and a flight of a vehicle
with rotor limits (its saturation in the summary, Fig. 8 and the report)."""

import json
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
from matplotlib.colors import to_rgb
import pytest

from netns import have_netns
from quadarm_sim.vehicle import DEFAULT_VEHICLE_TOML
from quadarm_sitl.analysis import paper_figures
from quadarm_sitl.analysis.paper_figures import _saturated_spans
from quadarm_sitl.analysis.plots import write_plots
from quadarm_sitl.analysis.recompute import recompute_summary
from quadarm_sitl.analysis.report import write_report
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog, read_log

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = {"fig4_path3d.png", "fig5_clik_errors.png", "fig6_ee_position.png",
           "fig6_ee_orientation.png", "fig7_tracking_errors.png", "fig8_rotor_thrusts.png",
           "fig9_joint_torques.png", "fig10_inertia_norm.png", "ee_error_split.png"}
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


def test_the_ee_error_split_adds_up_and_its_arm_part_is_the_joints_error(analysed):
    """The position parts sum to the EE error at every tick; the arm's part is what the
    joints' error against q_r moves the EE by (the arm's kinematics from Pinocchio, at the
    tilt the CLIK took), less the CLIK's own error e."""
    import pinocchio as pin
    from quadarm_iface.frames import rotation_from_zyx
    from quadarm_sim.description import EE_FRAME, build_xi_model
    from quadarm_sim.vehicle import load_vehicle
    from quadarm_sitl.analysis.error_split import ee_error_split

    log, _plots, report = analysed("inproc")
    split = ee_error_split(log)
    assert split is not None and split.t_s.size >= 999
    np.testing.assert_allclose(split.pos_vehicle_m + split.pos_arm_m, split.pos_total_m,
                               rtol=0, atol=1e-12)
    model = build_xi_model(load_vehicle(DEFAULT_VEHICLE_TOML))
    data, ee = model.createData(), model.getFrameId(EE_FRAME)

    def ee_in_body(q_joint):
        xi = np.concatenate([np.zeros(6), q_joint])
        pin.framesForwardKinematics(model, data, xi)
        return data.oMf[ee].translation.copy()

    internals = {t: d for t, d in log.topic(T.INTERNALS)}
    truths = [(t, d) for t, d in log.topic(T.TRUTH)][::97]
    checked = 0
    for t, d in truths:
        i = internals.get(t)
        if i is None:
            continue
        k = int(np.argmin(np.abs(split.t_s - d["t_s"])))
        zeta_r = np.asarray(i["zeta_r"])
        R_r = rotation_from_zyx([zeta_r[3], *i["sigma_b_clik"]])
        expected = (R_r @ (ee_in_body(np.asarray(d["q_joint_rad"])) - ee_in_body(zeta_r[4:]))
                    - np.asarray(i["clik_error"][:3]))
        np.testing.assert_allclose(split.pos_arm_m[k], expected, rtol=0, atol=1e-9)
        checked += 1
    assert checked > 10
    text = report.read_text()
    assert "## Where the EE error comes from" in text and "| position (m) |" in text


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
                                                 "fig10_inertia_norm.png",
                                                 "ee_error_split.png"}
    empty = FlightLog(log.path, False, {}, {})
    assert write_plots(empty, tmp_path / "empty") == []
    report = write_report(empty, {}, [], tmp_path / "empty")
    assert "cut short" in report.read_text()


# -- a vehicle with rotor limits --------------------------------------------------------
# [0, 10] N: the paper's vehicle on short_hop commands -4.2 to 14.8 N, so this vehicle
# saturates at both limits, every rotor, and still flies the 4 s (at [0, 6] N it diverges
# near 1.1 s: its hover needs ~5.2 N a rotor)
F_MIN, F_MAX = 0.0, 10.0


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    """A short_hop flight of the packaged vehicle with only its thrust limits changed,
    through the CLI (`run --config`, then `analyze`): (log, analysis dir)."""
    tmp = tmp_path_factory.mktemp("limited")
    text = DEFAULT_VEHICLE_TOML.read_text()
    for key, value in (("thrust_min_n", F_MIN), ("thrust_max_n", F_MAX)):
        text, n = re.subn(rf"^{key}\s*=.*$", f"{key} = {value!r}", text, flags=re.M)
        assert n == 1, key
    (tmp / "vehicle.toml").write_text(text)
    (tmp / "run.toml").write_text('vehicle = "vehicle.toml"\nscenario = "builtin:short_hop"\n')
    log = tmp / "limited.mcap"
    cli = [sys.executable, "-m", "quadarm_sitl.cli"]
    proc = subprocess.run([*cli, "run", "--transport", "inproc", "--config",
                           str(tmp / "run.toml"), "--quiet", "--log", str(log)],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = tmp / "analysis"
    proc = subprocess.run([*cli, "analyze", str(log), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return read_log(log), out


def _expected_saturated_s(log) -> np.ndarray:
    """Per rotor, the sum of the tick durations (to the next logged tick; the last one
    1 / control rate) whose logged command is within 1e-6 N of a limit, or beyond."""
    rows = log.topic(T.COMMANDS)
    t = np.array([d["t_s"] for _t, d in rows])
    f = np.array([d["rotor_thrust_n"] for _t, d in rows])
    dt = np.diff(np.append(t, t[-1] + 1.0 / log.config["conditions"]["control_rate_hz"]))
    sat = (f <= F_MIN + 1e-6) | (f >= F_MAX - 1e-6)
    return (sat * dt[:, None]).sum(axis=0)


def test_saturated_spans_follow_the_rule_and_its_tolerance():
    t = np.arange(6) * 0.1
    f = np.array([[5.0, F_MAX - 5e-7, -1.0, 5.0],         # rotor 2 within 1e-6 of the max
                  [5.0, F_MAX - 2e-6, -1.0, 5.0],          # ... now just outside
                  [F_MAX, 5.0, 5.0, 5.0],
                  [F_MAX + 1.0, 5.0, F_MIN + 1e-7, np.nan],  # beyond; NaN is not saturated
                  [5.0, 5.0, F_MIN + 1e-7, 5.0],
                  [5.0, 5.0, 5.0, F_MAX]])                 # the last tick lasts dt
    spans = _saturated_spans(t, f, F_MIN, F_MAX, dt=0.1)
    expected = [[(0.2, 0.4)], [(0.0, 0.1)], [(0.0, 0.2), (0.3, 0.5)], [(0.5, 0.6)]]
    assert len(spans) == 4
    for got, want in zip(spans, expected):
        assert np.allclose(got, want, atol=1e-12), (got, want)
    none = _saturated_spans(t, f, -1e9, 1e9, dt=0.1)        # the paper's "limits": none
    assert none == [[], [], [], []]
    upper_only = _saturated_spans(t, f, -1e9, F_MAX, dt=0.1)
    assert upper_only[2] == [] and np.allclose(upper_only[0], [(0.2, 0.4)])


def test_saturation_of_a_vehicle_with_limits_is_recomputed_from_the_commands(limited):
    log, out = limited
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stable"] is True and summary["rotor_limits_n"] == [F_MIN, F_MAX]
    expected = _expected_saturated_s(log)
    assert np.all(expected > 0.0)                 # every rotor saturates: the test can fail
    f = np.array([d["rotor_thrust_n"] for _t, d in log.topic(T.COMMANDS)])
    assert (f <= F_MIN + 1e-6).any() and (f >= F_MAX - 1e-6).any()   # both limits
    assert np.allclose(summary["rotor_saturated_s"], expected, rtol=0.0, atol=1e-9)
    assert recompute_summary(log)["rotor_saturated_s"] == summary["rotor_saturated_s"]
    own = log.run_summary
    for k in ("rotor_limits_n", "rotor_saturated_s"):      # the run's own, when it has them
        if k in own:
            assert summary[k] == own[k], k
    # the keys sit by the thrust range, in the summary and in the report's metrics
    keys = list(summary)
    i = keys.index("rotor_thrust_max_n")
    assert keys[i + 1:i + 3] == ["rotor_limits_n", "rotor_saturated_s"]

    text = (out / "report.md").read_text()
    row = next(line for line in text.splitlines() if "time each rotor spent saturated" in line)
    assert f"{F_MIN:g} to {F_MAX:g} N" in row
    for v in summary["rotor_saturated_s"]:
        assert f"{v:.3f}" in row
    assert "`rotor_saturated_s`" in text and "`rotor_limits_n`" in text
    assert "differs" not in text
    _assert_valid_png(out / "fig8_rotor_thrusts.png")


def _fig8(log, tmp_path, monkeypatch):
    """Draw Fig. 8 of the log and return its axes (kept open for the test)."""
    figs = []
    monkeypatch.setattr(paper_figures, "finish", lambda fig, path: figs.append(fig) or path)
    assert paper_figures.fig8_rotor_thrusts(log, tmp_path) is not None
    (ax,) = figs[0].axes
    return ax


def test_fig8_draws_the_limits_and_shades_the_saturated_spans(limited, tmp_path,
                                                               monkeypatch):
    log, out = limited
    ax = _fig8(log, tmp_path, monkeypatch)
    title = ax.get_title()
    assert "negative thrust allowed" not in title and f"limits {F_MIN:g} to {F_MAX:g} N" in title
    dashed = sorted(line.get_ydata()[0] for line in ax.get_lines()
                    if line.get_linestyle() == "--")
    assert dashed == [F_MIN, F_MAX]
    # one shaded span per run of saturated ticks, in the rotor's colour; their lengths add
    # up to the rotor's time saturated
    summary = json.loads((out / "summary.json").read_text())
    colors = [line.get_color() for line in ax.get_lines()[:4]]
    spans = ax.patches
    assert spans
    for i in range(4):
        mine = [p for p in spans if np.allclose(p.get_facecolor()[:3], to_rgb(colors[i]))]
        assert mine, i
        length = sum(p.get_bbox().width for p in mine)
        assert length == pytest.approx(summary["rotor_saturated_s"][i], abs=1e-9)
        assert all(p.get_alpha() == pytest.approx(0.15) for p in mine)
    paper_figures.plt.close("all")


def test_the_papers_vehicle_has_far_limits_and_no_saturation(analysed, tmp_path,
                                                              monkeypatch):
    log, _plots, report = analysed("inproc")
    summary = recompute_summary(log)
    assert summary["rotor_limits_n"] == [-100.0, 100.0]
    assert summary["rotor_saturated_s"] == [0.0] * 4
    row = next(line for line in report.read_text().splitlines()
               if "time each rotor spent saturated" in line)
    assert "-100 to 100 N; saturated rotors 1-4: 0.000, 0.000, 0.000, 0.000 s" in row
    ax = _fig8(log, tmp_path, monkeypatch)
    assert "limits -100 to 100 N" in ax.get_title()
    # limits far outside the thrusts flown are not drawn (the curves keep their scale)
    assert not ax.patches and not [line for line in ax.get_lines()
                                   if line.get_linestyle() == "--"]
    paper_figures.plt.close("all")


def test_a_summary_without_the_saturation_keys_is_still_compared(limited, tmp_path):
    """A log whose own summary has no `rotor_limits_n` / `rotor_saturated_s` (a version
    without them wrote it): the recomputed summary has them, in their place; the report
    compares the rest."""
    flown, _out = limited
    own = dict(flown.run_summary or recompute_summary(flown))
    for k in ("rotor_limits_n", "rotor_saturated_s"):
        own.pop(k, None)
    log = FlightLog(flown.path, flown.complete,
                    {**flown.metadata, "summary": {"json": json.dumps(own)}}, flown.messages)
    assert "rotor_saturated_s" not in (log.run_summary or {})
    again = recompute_summary(log)
    keys = list(again)
    i = keys.index("rotor_thrust_max_n")
    assert keys[i + 1:i + 3] == ["rotor_limits_n", "rotor_saturated_s"]
    assert np.allclose(again["rotor_saturated_s"], _expected_saturated_s(log), atol=1e-9)
    text = write_report(log, again, [], tmp_path).read_text()
    row = next(line for line in text.splitlines() if line.startswith("| `rotor_saturated_s`"))
    assert row.rstrip().endswith("|  |")             # nothing to compare with: no "differs"
