"""What `analyze` draws and writes says what the flight did: Fig. 4's labels are legible
(no two overprint, none off the figure), the paper's reference lines are drawn on the
paper's task only, the world's figure has a panel for what the world did and none for
what it did not, and the report's words and rows follow the flight's numbers.

Real in-process flights, logged: the smoke hop, a push on a wall (a path flat in y and
z, a world without wind), a hover (its steady state at the noise level), the paper's
task in wind shortened to 8 s (a steady error far above the noise), and the paper's
task with Table II gains (it diverges in about 5 s)."""

from __future__ import annotations

from pathlib import Path

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from quadarm_sitl.analysis import paper_figures
from quadarm_sitl.config import config_record, load_run_config
from quadarm_sitl.config.files import BUILTIN
from quadarm_sitl.flight.inproc import run_inproc
from quadarm_sitl.flightlog.reader import FlightLog, read_log
from quadarm_sitl.flightlog.recorder import FlightRecorder

pytestmark = pytest.mark.slow

# the wind built-in's wind with its helix a fifth as long (half a turn in 8 s)
WIND_8S = (("duration_s = 36.0", "duration_s = 8.0"),
           ("move_duration_s = 31.0", "move_duration_s = 6.2"),
           ("turns = 2.5", "turns = 0.5"))
FLIGHTS = {"short_hop": {"scenario": "builtin:short_hop"},
           "push_wall": {"scenario": "builtin:push_wall"},
           "hover": {"scenario": "builtin:hover"},
           "helix_in_wind_8s": {"scenario": WIND_8S},
           "paper_table2": {"gains": "table2"}}


def _scenario_file(tmp: Path, edits) -> str:
    text = BUILTIN["helix_in_wind"].read_text()
    for old, new in edits:
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp / "helix_in_wind_8s.toml"
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, FlightLog]:
    tmp = tmp_path_factory.mktemp("flights")
    out = {}
    for name, overrides in FLIGHTS.items():
        overrides = dict(overrides)
        if isinstance(overrides.get("scenario"), tuple):
            overrides["scenario"] = _scenario_file(tmp, overrides["scenario"])
        cfg = load_run_config(overrides=overrides)
        path = tmp / f"{name}.mcap"
        with FlightRecorder(path, config_record(cfg), cfg.seed, "inproc") as rec:
            rec.finish(run_inproc(cfg, recorder=rec))
        out[name] = read_log(path)
    return out


def _drawn(module, figure, log: FlightLog, out: Path, monkeypatch):
    """The figure `figure` draws for the log, laid out as it is saved, on a canvas of
    its own again (saving closes it)."""
    figs = []
    real = module.finish
    monkeypatch.setattr(module, "finish", lambda fig, path: figs.append(fig) or real(fig, path))
    assert figure(log, out) is not None
    (fig,) = figs
    FigureCanvasAgg(fig).draw()
    return fig


def _texts_3d(ax) -> list[tuple[str, object]]:
    """Every tick label the 3-D axes draw (the ticks within the view) and the three axis
    names, named for a failure's message."""
    out = []
    for name, axis in zip("xyz", (ax.xaxis, ax.yaxis, ax.zaxis)):
        lo, hi = sorted(axis.get_view_interval())
        eps = 1e-9 * max(hi - lo, 1e-12)
        locs = axis.get_majorticklocs()
        for loc, tick in zip(locs, axis.get_major_ticks(len(locs))):
            if lo - eps <= loc <= hi + eps and tick.label1.get_text():
                out.append((f"{name} tick {tick.label1.get_text()}", tick.label1))
        out.append((f"{name} label", axis.label))
    return out


@pytest.mark.parametrize("name", ["short_hop", "push_wall", "hover", "helix_in_wind_8s"])
def test_fig4s_labels_neither_overprint_nor_leave_the_figure(logs, name, tmp_path,
                                                            monkeypatch):
    fig = _drawn(paper_figures, paper_figures.fig4_path3d, logs[name], tmp_path, monkeypatch)
    renderer = fig.canvas.get_renderer()
    boxes = [(what, text.get_window_extent(renderer)) for what, text in _texts_3d(fig.axes[0])]
    assert sum(what.endswith("label") for what, _b in boxes) == 3
    assert len(boxes) >= 3 + 3 * 2                         # two ticks an axis at least
    outside = [what for what, b in boxes
               if not (fig.bbox.contains(b.x0, b.y0) and fig.bbox.contains(b.x1, b.y1))]
    assert not outside
    overprinted = [(a, b) for i, (a, box_a) in enumerate(boxes)
                   for b, box_b in boxes[i + 1:] if box_a.overlaps(box_b)]
    assert not overprinted


def _paper_lines(ax) -> list[str]:
    return [line.get_label() for line in ax.get_lines() if "paper" in line.get_label()]


@pytest.mark.parametrize("name, figure", [("fig7", paper_figures.fig7_tracking_errors),
                                          ("fig5", paper_figures.fig5_clik_errors)])
def test_the_papers_peaks_are_drawn_on_the_papers_task_only(logs, name, figure, tmp_path,
                                                            monkeypatch):
    paper = _drawn(paper_figures, figure, logs["paper_table2"], tmp_path, monkeypatch)
    assert [len(_paper_lines(ax)) for ax in paper.axes] == [1, 1]
    assert all(_paper_lines(ax)[0].startswith(f"paper Fig. {name[3:]}") for ax in paper.axes)
    for other in ("short_hop", "helix_in_wind_8s"):
        fig = _drawn(paper_figures, figure, logs[other], tmp_path, monkeypatch)
        assert len(fig.axes) == 2 and not any(_paper_lines(ax) for ax in fig.axes), other


def _panels(fig) -> dict[str, list[str]]:
    """The world figure's panels by their y label: the labels of their curves."""
    return {ax.get_ylabel(): [line.get_label() for line in ax.get_lines()
                              if not line.get_label().startswith("_")]
            for ax in fig.axes}


ERRORS = {"EE position error [m]", "EE orientation error [rad]"}


def test_the_world_figure_has_a_panel_for_what_acted_only(logs, tmp_path, monkeypatch):
    from quadarm_sitl.analysis import world_figure
    wall = _panels(_drawn(world_figure, world_figure.world_figure, logs["push_wall"],
                          tmp_path, monkeypatch))
    assert set(wall) == {"force [N]"} | ERRORS              # no wind, no push, no payload
    assert wall["force [N]"] == ["contact force"]
    wind = _panels(_drawn(world_figure, world_figure.world_figure, logs["helix_in_wind_8s"],
                          tmp_path, monkeypatch))
    assert set(wind) == {"wind (world) [m/s]"} | ERRORS
    assert wind["wind (world) [m/s]"] == ["wind x", "wind y", "wind z", "speed"]
    assert world_figure.world_figure(logs["short_hop"], tmp_path) is None   # still air


def _report(log: FlightLog, tmp_path: Path) -> tuple[str, dict]:
    from quadarm_sitl.analysis.recompute import recompute_summary
    from quadarm_sitl.analysis.report import write_report
    summary = recompute_summary(log)
    return write_report(log, summary, [], tmp_path).read_text(), summary


def _this_run(text: str) -> str:
    note = next(line for line in text.splitlines() if line.startswith("Note: the paper's plant"))
    return note[note.index("This run"):]


# the flown vehicle's (the paper's) pose sensor: 1 mm bias + 5 mm standard deviation
POSITION_NOISE_M = 0.001 + 0.005


def test_the_reports_steady_state_follows_the_numbers(logs, tmp_path):
    text, s = _report(logs["helix_in_wind_8s"], tmp_path / "wind")
    said = _this_run(text)
    assert s["ee_pos_err_final_m"] > 2 * POSITION_NOISE_M          # the wind's steady error
    assert "at the noise level" not in said and "above the noise level" in said
    assert f"{1e3 * s['ee_pos_err_final_m']:.1f} mm" in said
    assert f"{s['ee_pos_err_final_m'] / POSITION_NOISE_M:.0f}x" in said
    assert "The world acted on this flight" in said
    text, s = _report(logs["hover"], tmp_path / "hover")
    said = _this_run(text)
    assert s["ee_pos_err_final_m"] <= 2 * POSITION_NOISE_M
    assert "at the noise level" in said and "above the noise level" not in said
    assert "(within the paper's ~4e-2 m)" in said and "world" not in said
    text, s = _report(logs["paper_table2"], tmp_path / "table2")
    said = _this_run(text)
    assert s["stable"] is False and "it has no steady state" in said
    assert "noise level" not in said


def test_the_reports_metrics_have_a_row_for_each_world_key(logs, tmp_path):
    text, s = _report(logs["push_wall"], tmp_path)
    own = logs["push_wall"].run_summary["world"]
    assert set(s["world"]) == set(own) and s["world"]["contact_force_max_n"] > 0.1
    rows = {line.split(" | ")[0].strip("| `"): line for line in text.splitlines()
            if line.startswith("| `world")}
    assert set(rows) == {f"world.{k}" for k in s["world"]}
    units = {"wind_speed_max_m_s": "m/s", "contact_force_max_n": "N",
             "contact_force_mean_n": "N", "contact_time_s": "s", "payload_held_s": "s",
             "push_force_max_n": "N"}
    for k, v in s["world"].items():
        cells = [c.strip() for c in rows[f"world.{k}"].strip("|").split("|")]
        assert cells[1].split()[0] == cells[2]
        if isinstance(v, (int, float)):
            assert float(cells[2]) == pytest.approx(v, rel=5e-3)
        else:                       # the grasp of a payload push_wall does not have
            assert cells[2] == ("n/a" if v is None else str(v)), cells
        if k in units:
            assert cells[1].endswith(f" {units[k]}"), cells
    text, _s = _report(logs["short_hop"], tmp_path / "still")
    assert "| `world.` " not in text and "| `world` | n/a |" in text   # still air


def test_the_caveat_names_a_flight_of_another_task(logs, tmp_path):
    other, _s = _report(logs["short_hop"], tmp_path / "hop")
    assert "not the paper's task (`builtin:paper_helix`)" in other
    paper, _s = _report(logs["paper_table2"], tmp_path / "paper")
    assert "not the paper's task" not in paper
