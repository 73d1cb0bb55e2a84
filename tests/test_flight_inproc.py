"""The paper's task flown in one process: the acceptance criteria of the flying core."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadarm_sitl.config import load_run_config
from quadarm_sitl.flight.inproc import run_inproc

SUMMARY_KEYS = {
    "stable", "sim_time_s", "wall_time_s", "rtf", "ee_pos_err_max_m", "ee_rot_err_max_rad",
    "ee_pos_err_final_m", "ee_rot_err_final_rad", "ik_pos_err_max_m", "ik_rot_err_max_rad",
    "rotor_thrust_min_n", "rotor_thrust_max_n", "joint_torque_max_nm", "diverged_at_s", "config",
}


def fly(**overrides):
    return run_inproc(load_run_config(overrides=overrides))


@pytest.fixture(scope="module")
def paper_runs():
    return {seed: fly(gains="default", conditions="paper", seed=seed) for seed in range(1, 6)}


@pytest.mark.parametrize("seed", range(1, 6))
def test_default_gains_paper_conditions_meet_the_bar(paper_runs, seed):
    s = paper_runs[seed]
    assert s["stable"] and s["diverged_at_s"] is None
    assert s["sim_time_s"] == pytest.approx(36.0)
    assert s["ee_pos_err_max_m"] <= 0.08
    assert s["ee_rot_err_max_rad"] <= 0.07
    assert s["ee_pos_err_final_m"] <= 0.01
    assert s["ee_rot_err_final_rad"] <= 0.01


def test_the_paper_flight_keeps_its_reference_numbers(paper_runs):
    """The numbers of seed 1 in tests/data/reference_flight.json, flown with the plant
    integrated at 1 kHz (work on speed never changes the results). The plant takes one
    RK4 step a 4 ms tick (test_plant_rate_flies_as_a_4_khz_plant: the path moves by
    ~5e-10 m), which moves these numbers by up to 3e-9 relative: the tolerance is 1e-8
    relative."""
    ref = json.loads((Path(__file__).parent / "data" / "reference_flight.json").read_text())
    for key, value in ref["metrics"].items():
        assert paper_runs[1][key] == pytest.approx(value, rel=1e-8, abs=1e-15), key


def test_seeds_change_the_noise_and_the_same_seed_repeats(paper_runs):
    again = fly(gains="default", conditions="paper", seed=1)
    for key in ("ee_pos_err_max_m", "ee_rot_err_final_rad", "rotor_thrust_max_n"):
        assert again[key] == paper_runs[1][key]
    assert paper_runs[1]["ee_pos_err_final_m"] != paper_runs[2]["ee_pos_err_final_m"]


def test_ideal_conditions_lower_the_final_error_at_least_5x(paper_runs):
    ideal = fly(gains="default", conditions="ideal", seed=1)
    assert ideal["stable"]
    worst_pos = min(s["ee_pos_err_final_m"] for s in paper_runs.values())
    worst_rot = min(s["ee_rot_err_final_rad"] for s in paper_runs.values())
    assert ideal["ee_pos_err_final_m"] * 5 <= worst_pos
    assert ideal["ee_rot_err_final_rad"] * 5 <= worst_rot
    assert ideal["config"]["conditions"]["sensor_noise"] is False


def test_summary_has_the_contract_keys(paper_runs):
    s = paper_runs[1]
    assert SUMMARY_KEYS <= set(s)
    assert len(s["joint_torque_max_nm"]) == 5
    cfg = s["config"]
    assert cfg["gains_name"] == "default" and cfg["conditions_name"] == "paper"
    assert cfg["seed"] == 1 and cfg["scenario"]["name"] == "paper_helix"
    assert "inertia_scaling" in cfg["model_decisions"]


def test_table2_divergence_is_detected_and_reported_by_the_cli(tmp_path):
    out = tmp_path / "table2.json"
    proc = subprocess.run(
        [sys.executable, "-m", "quadarm_sitl.cli", "run", "--transport", "inproc",
         "--gains", "table2", "--conditions", "paper", "--seed", "3", "--summary", str(out)],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "DIVERGED" in proc.stdout
    s = json.loads(out.read_text())
    assert s["stable"] is False
    assert 0.0 < s["diverged_at_s"] < 36.0
    assert s["sim_time_s"] < 36.0
    assert s["divergence_reason"]
    from quadarm_sitl.flight.metrics import DivergenceKind
    assert s["divergence_kind"] in {k.value for k in DivergenceKind} - {"failsafe"}


@pytest.mark.slow
@pytest.mark.netns
def test_cli_runs_the_default_flight_and_writes_the_summary(tmp_path):
    out = tmp_path / "run.json"
    proc = subprocess.run(
        [sys.executable, "-m", "quadarm_sitl.cli", "run", "--transport", "inproc",
         "--conditions", "ideal", "--seed", "4", "--summary", str(out)],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "STABLE" in proc.stdout
    s = json.loads(out.read_text())
    assert SUMMARY_KEYS <= set(s) and s["stable"] is True
    assert s["config"]["conditions_name"] == "ideal"


def test_bad_configuration_stops_with_the_field_named(tmp_path):
    bad = tmp_path / "run.toml"
    bad.write_text('gains = "default"\nplant_rate_hz = 1100.0\n')
    proc = subprocess.run([sys.executable, "-m", "quadarm_sitl.cli", "run", "--config", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "run.plant_rate_hz" in proc.stderr


def test_the_tuned_profile_beats_default_on_every_ee_error(paper_runs):
    """`tuned` (docs/gains.md: the search of examples/sweeps/beat_default_tune.toml) flies
    the paper task with less EE error than `default`, peak and final, position and
    orientation (seed 1 here; the fresh seeds 101-105 are in docs/gains.md)."""
    tuned = fly(gains="tuned", conditions="paper", seed=1)
    assert tuned["stable"]
    for key in ("ee_pos_err_max_m", "ee_rot_err_max_rad", "ee_pos_err_final_m",
                "ee_rot_err_final_rad"):
        assert tuned[key] < paper_runs[1][key], key


@pytest.mark.slow
def test_plant_rate_flies_as_a_4_khz_plant(tmp_path):
    """The plant's default rate (one RK4 step a control tick: commands are held over it,
    the motor lag's response is exact at the RK4 stages) flies the paper task within
    1e-6 m / 1e-6 rad of a 4 kHz RK4 flight, on the whole path of the EE and the vehicle."""
    paths = {}
    for rate in (None, 4000.0):
        trace = tmp_path / f"{rate}.npz"
        run_inproc(load_run_config(overrides={"plant_rate_hz": rate}), trace_path=trace)
        paths[rate] = np.load(trace)
    assert load_run_config().plant_rate_hz == 250.0
    for body in ("ee", "vehicle"):
        ours, fine = paths[None][body], paths[4000.0][body]
        assert ours.shape == fine.shape == (9000, 7)
        assert np.abs(ours[:, 1:4] - fine[:, 1:4]).max() <= 1e-6, body
        assert np.abs(ours[:, 4:7] - fine[:, 4:7]).max() <= 1e-6, body
