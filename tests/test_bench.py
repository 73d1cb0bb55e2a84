"""The bench is a tool, not a test: no wall time is asserted. What is: each figure is the
one its own measurements give (the flights the bench flew, read back from its temporary
folder; its baselines), the table says what the JSON says, and a figure from known timings
is the one computed by hand."""

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from identity import assert_same_summary
from netns import in_netns
from quadarm_sitl.bench.suite import stats

FLIGHTS = {"lockstep_rtf_log_on": "on0", "lockstep_rtf_live": "live0",
           "lockstep_rtf_log_off": "off0", "inproc_rtf": "in0"}
INPROC_PARTS = {"truth", "sensors", "reference", "controller", "failsafe", "metrics", "plant",
                "log", "loop"}
# the table's rows: a figure's JSON key path and unit in the value column, and the targets
# whose verdicts ("met" / "NOT met") the last column gives, in order
ROWS = {
    "lockstep wire RTF, log on": (("lockstep_rtf_log_on",), "x",
                                  ["lockstep RTF >= 0.6x the floor's", "lockstep_rtf_log_on >= 12"]),
    "lockstep wire RTF, log on, --live without a client": (
        ("lockstep_rtf_live",), "x", ["--live, no client: >= 0.95 of log on"]),
    "lockstep wire RTF, log off": (("lockstep_rtf_log_off",), "x", []),
    "in-process RTF": (("inproc_rtf",), "x", ["inproc_rtf >= 30"]),
    "in-process tick (log on)": (("inproc_tick_us",), " us", ["inproc_tick <= 60 ABA"]),
    "lockstep CPU a tick, both processes and the log": (
        ("lockstep_cpu_aba", "both"), " ABA", ["lockstep CPU <= 1.5x in-process"]),
    "the simulator process's tick (log on)": (
        ("lockstep_cpu_aba", "simulator"), " ABA",
        ["simulator CPU <= 1.3x in-process less the controller"]),
    "the controller process's wire work": (("controller_wire_aba",), " ABA",
                                           ["controller's wire work <= 25 ABA"]),
    "4 lockstep pairs at once, RTFs summed": (("contention_ratio",), "x",
                                              ["4 pairs >= 1.5x one alone, identical"]),
    "real-time deadline misses": (("realtime_deadline_miss_pct",), " %",
                                  ["realtime misses <= pacing + 0.5 pp"]),
    "sensor-to-actuation latency p50": (("latency_p50_ms",), " ms", ["latency_p50 <= 0.5 ms"]),
    "sensor-to-actuation latency p99": (("latency_p99_ms",), " ms", ["latency_p99 <= 1.0 ms"]),
    "sweep of 8 in-process flights (`quadarm-sitl sweep`, Ray start included), wall time": (
        ("sweep_wall_s",), " s", ["sweep_speedup <= 0.6"]),
}


@pytest.fixture(scope="module")
def bench():
    """One quick bench of one repeat: (bench.json, bench.md, the folder of what it flew).
    In a private network namespace: the sweep figure starts a local Ray instance, which
    listens on every interface (the wire runs make their own namespaces inside it). Its
    temporary folder (TMPDIR) short: Ray's sockets live there, their paths 107 bytes at most."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-"))
    try:
        out = tmp / "out"
        proc = subprocess.run(in_netns([sys.executable, "-m", "quadarm_sitl.cli", "bench",
                                        "--quick", "--repeats", "1", "--out", str(out)]),
                              capture_output=True, text=True, timeout=600,
                              env=dict(os.environ, TMPDIR=str(tmp)))
        assert proc.returncode == 0, proc.stderr
        (flown,) = tmp.glob("quadarm-bench-*")
        yield (json.loads((out / "bench.json").read_text()), (out / "bench.md").read_text(),
               flown)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _summary(flown: Path, name: str) -> dict:
    return json.loads((flown / f"{name}.json").read_text())


def _figures(result: dict, path=()) -> dict:
    """Every {median, min, max, n} of the result, by its key path."""
    if {"median", "min", "max", "n"} <= set(result):
        return {path: result}
    return {k: v for key, value in result.items() if isinstance(value, dict)
            for k, v in _figures(value, (*path, key)).items()}


def _at(result: dict, path: tuple) -> dict:
    for key in path:
        result = result[key]
    return result


def test_every_figure_is_the_one_its_flights_and_baselines_give(bench):
    from quadarm_sitl.config import load_run_config

    result, _md, flown = bench
    figures = _figures(result)
    assert len(figures) > 60
    for path, figure in figures.items():     # one repeat: each figure is its one value
        assert figure["n"] == 1 and figure["min"] == figure["median"] == figure["max"], path
    med = {path: figure["median"] for path, figure in figures.items()}
    for key, name in FLIGHTS.items():
        flight = _summary(flown, name)
        assert flight["sim_time_s"] == 4.0 and med[(key,)] == flight["rtf"], key  # short_hop
    rt = _summary(flown, "rt0")["wire"]
    assert med[("realtime_deadline_miss_pct",)] == rt["realtime"]["deadline_miss_pct"]
    assert med[("latency_p50_ms",)] == rt["lockstep"]["reply_latency_ms"]["p50"]
    assert med[("latency_p99_ms",)] == rt["lockstep"]["reply_latency_ms"]["p99"]
    for p in ("p50", "p99", "max"):
        assert med[("realtime_tick_period_ms", p)] == rt["realtime"]["tick_period_ms"][p]
    # each lockstep process's CPU a tick: the log-on flight's, in the run's ABA units
    on = _summary(flown, "on0")["wire"]
    aba_cpu_us = med[("aba_cpu_us",)]
    for process in ("simulator", "controller", "simulator_wire", "controller_step"):
        assert med[("lockstep_cpu_aba", process)] == pytest.approx(
            on["cpu_time_s"][process] / on["lockstep"]["ticks"] * 1e6 / aba_cpu_us), process
    # the floor: one plant and one controller step a tick of the run
    breakdown = {k: med[("breakdown_us_per_tick", k)] for k in result["breakdown_us_per_tick"]}
    assert breakdown["floor_total"] == breakdown["plant_step"] + breakdown["controller_step"]
    assert med[("baseline_floor_rtf",)] == pytest.approx(
        load_run_config().dt_s * 1e6 / breakdown["floor_total"])
    assert result["ratios"]["lockstep_rtf_log_on / floor_rtf"] == pytest.approx(
        _summary(flown, "on0")["rtf"] / med[("baseline_floor_rtf",)])
    # the in-process tick part by part, in us and in ABA units: the parts add up to the tick
    aba_us = med[("aba_us",)]
    assert set(result["inproc_parts_us"]) == INPROC_PARTS
    assert med[("inproc_tick_aba",)] == pytest.approx(med[("inproc_tick_us",)] / aba_us)
    for part in INPROC_PARTS:
        assert med[("inproc_parts_aba", part)] == pytest.approx(
            med[("inproc_parts_us", part)] / aba_us), part
    assert sum(med[("inproc_parts_us", p)] for p in INPROC_PARTS) == pytest.approx(
        med[("inproc_tick_us",)], rel=0.02)
    # lockstep under load: the pairs at once fly the flight alone, bit for bit
    alone = _summary(flown, "alone")
    pairs = [_summary(flown, f"pair{i}") for i in range(result["contending_pairs"])]
    for pair in pairs:
        assert_same_summary(pair, alone)
    assert result["contention_identical"] is True
    assert med[("contention_ratio",)] == pytest.approx(
        sum(p["rtf"] for p in pairs) / alone["rtf"])
    # the sweep flew its flights, and its ratio is its two wall times'
    swept = list((flown / "sweep0" / "out" / "flights").glob("*/summary.json"))
    assert len(swept) == result["sweep_flights"] == 8
    assert med[("sweep_speedup",)] == pytest.approx(med[("sweep_wall_s",)] /
                                                    med[("serial_wall_s",)])


def _fmt(figure: dict, unit: str = "") -> str:
    return f"{figure['median']:.3g}{unit} ({figure['min']:.3g} .. {figure['max']:.3g})"


def _rows(md: str) -> dict[str, list[str]]:
    """The table rows of bench.md, by their first cell: the other cells."""
    cells = [[c.strip() for c in line.strip().strip("|").split("|")]
             for line in md.splitlines() if line.startswith("| ")]
    return {c[0]: c[1:] for c in cells}


def test_the_table_says_what_the_json_says(bench):
    result, md, _flown = bench
    rows = _rows(md)
    for label, (path, unit, targets) in ROWS.items():
        value, *_baseline, verdicts = rows[label]
        assert value.startswith(_fmt(_at(result, path), unit)), (label, value)
        said = [w for w in verdicts.replace("NOT met", "NOT_met").split()
                if w.strip(",:;") in ("met", "NOT_met")]
        assert [w.strip(",:;") == "met" for w in said] == \
            [result["targets"][t] for t in targets], (label, verdicts)
    assert sum(len(t) for *_, t in ROWS.values()) == len(result["targets"])
    for part, figure in result["breakdown_us_per_tick"].items():
        assert rows[part] == [_fmt(figure)], part
    for part in INPROC_PARTS:
        assert rows[part] == [_fmt(result["inproc_parts_us"][part]),
                              _fmt(result["inproc_parts_aba"][part])], part


def test_a_figure_of_known_timings_is_their_median_min_and_max():
    assert stats([0.3, 0.1, 0.2, 0.9]) == {"median": 0.25, "min": 0.1, "max": 0.9, "n": 4}
    assert stats([7]) == {"median": 7.0, "min": 7.0, "max": 7.0, "n": 1}


def test_the_process_cpu_figures_are_each_process_over_its_ticks_in_aba_units():
    from quadarm_sitl.bench.suite import _process_cpu
    flight = {"wire": {"cpu_time_s": {"simulator": 0.9, "controller": 0.6,
                                      "simulator_wire": 0.3, "controller_step": 0.36},
                       "lockstep": {"ticks": 1000}}}
    baselines = {"cpu": [{"aba_cpu_us": 3.0, "tick_cpu_us": 600.0}],
                 "parts": [{"parts_aba": {"controller": 80.0}}]}
    out = _process_cpu([flight], baselines)
    assert out["lockstep_cpu_aba"]["simulator"]["median"] == pytest.approx(300.0)   # 900 us
    assert out["lockstep_cpu_aba"]["controller"]["median"] == pytest.approx(200.0)
    assert out["lockstep_cpu_aba"]["both"]["median"] == pytest.approx(500.0)
    assert out["inproc_cpu_aba"]["median"] == pytest.approx(200.0)
    assert out["inproc_cpu_aba_less_controller"]["median"] == pytest.approx(120.0)
    assert out["controller_wire_aba"]["median"] == pytest.approx(80.0)     # 600 - 360 us
    assert out["lockstep_cpu_aba"]["simulator_flight"]["median"] == pytest.approx(200.0)
    assert out["controller_step_over_inproc"]["median"] == pytest.approx(1.5)   # 120 / 80
