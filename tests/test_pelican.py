"""The physical Pelican (builtin:pelican): its file, the rotor lag up/down, the allocation
within the thrust limits, `rotor_saturated_s`, and `--vehicle`."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from quadarm_sim.rotors import (SATURATION_TOLERANCE_N, RotorModel, allocation_matrix,
                                saturated)
from quadarm_sim.tomlcheck import ConfigError, load_toml
from quadarm_sim.vehicle import (DEFAULT_VEHICLE_TOML, PELICAN_VEHICLE_TOML, load_vehicle,
                                 vehicle_from_dict)
from quadarm_sitl.commands.loading import vehicle_overrides
from quadarm_sitl.commands.options import common_argv
from quadarm_sitl.config.files import VEHICLES
from quadarm_sitl.config import config_record, model_decisions
from quadarm_sitl.config import BUILTIN, load_run_config
from quadarm_sitl.controller.allocation import (EXACT, ROLL_PITCH, THRUST, YAW,
                                                RotorAllocation)
from quadarm_sitl.flight.inproc import run_inproc
from quadarm_sitl.flight.summary import format_summary
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import read_log
from quadarm_sitl.flightlog.recorder import FlightRecorder

F_MAX = 9.9865e-6 * 838.0 ** 2          # RotorS: motor_constant * max_rot_velocity^2
TOL = 1e-9
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]


@pytest.fixture(scope="module")
def pelican():
    return load_vehicle(PELICAN_VEHICLE_TOML)


@pytest.fixture(scope="module")
def paper():
    return load_vehicle(DEFAULT_VEHICLE_TOML)


# -- the file ---------------------------------------------------------------------------

def test_pelican_file_has_the_rotors_simulator_values(pelican, paper):
    assert BUILTIN["pelican"] == PELICAN_VEHICLE_TOML and PELICAN_VEHICLE_TOML.is_file()
    assert pelican.body.mass_kg == 1.0
    assert pelican.body.inertia_diag_kg_m2 == (0.01, 0.01, 0.02)
    r = pelican.rotors
    assert r.arm_length_m == 0.21
    assert r.thrust_coeff_n_s2 == 9.9865e-6
    assert r.drag_to_thrust_m == pytest.approx(0.016, rel=1e-12)
    assert r.drag_coeff_n_m_s2 == pytest.approx(0.016 * 9.9865e-6, rel=1e-12)
    assert r.thrust_min_n == 0.0
    assert abs(r.thrust_max_n - F_MAX) <= 0.01 and F_MAX == pytest.approx(7.013, abs=1e-3)
    assert (r.motor_time_constant_up_s, r.motor_time_constant_down_s) == (0.0125, 0.025)
    assert r.has_limits and r.has_lag
    # the arm, the sensors and gravity are the paper's
    assert pelican.arm == paper.arm and pelican.sensors == paper.sensors
    assert pelican.gravity_m_s2 == paper.gravity_m_s2
    # the paper's vehicle: an ideal rotor, limited to what the wire carries
    assert paper.rotors.has_limits and not paper.rotors.has_lag
    assert (paper.rotors.thrust_min_n, paper.rotors.thrust_max_n) == (-100.0, 100.0)
    assert paper.body.inertia_diag_kg_m2 == (1.24, 1.24, 2.48)


def test_the_single_time_constant_is_refused_by_name():
    data = load_toml(DEFAULT_VEHICLE_TOML)
    data["rotors"]["motor_time_constant_s"] = 0.02
    with pytest.raises(ConfigError, match=r"vehicle\.rotors\.motor_time_constant_s: replaced by "
                                          r"motor_time_constant_up_s and "
                                          r"motor_time_constant_down_s"):
        vehicle_from_dict(data)


def test_rotors_module_needs_no_pinocchio():
    code = ("import sys; import quadarm_sim.rotors as r; "
            "assert 'pinocchio' not in sys.modules, 'pinocchio imported'; "
            "print(r.SATURATION_TOLERANCE_N)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) == SATURATION_TOLERANCE_N == 1e-6


def test_saturated_per_rotor_and_none_without_limits(pelican, paper):
    hi = pelican.rotors.thrust_max_n
    cmd = np.array([0.0, hi - 0.5e-6, 3.0, -1.0])
    np.testing.assert_array_equal(saturated(cmd, pelican.rotors), [True, True, False, True])
    cmd = np.array([2e-6, hi - 2e-6, hi + 1.0, 1e-7])
    np.testing.assert_array_equal(saturated(cmd, pelican.rotors), [False, False, True, True])
    unlimited = dataclasses.replace(paper.rotors, thrust_min_n=-1e9, thrust_max_n=1e9)
    np.testing.assert_array_equal(saturated(np.array([-1e10, 0.0, 1e10, 5.0]), unlimited),
                                  [False] * 4)
    np.testing.assert_array_equal(saturated(np.array([-150.0, 0.0, 100.0, 5.0]), paper.rotors),
                                  [True, False, True, False])


# -- the rotor lag ----------------------------------------------------------------------

def _time_to_fraction(rotors, start_n: float, command_n: float, dt: float = 1e-3) -> float:
    """Time for the thrust to cover 1 - 1/e of the step start -> command."""
    rm = RotorModel(rotors)
    rm.reset(np.full(4, start_n))
    goal = start_n + (1.0 - math.exp(-1.0)) * (command_n - start_n)
    for k in range(1, 1000):
        f = rm.over_step(np.full(4, command_n), dt)[2][0]
        if (f - goal) * math.copysign(1.0, command_n - start_n) >= 0.0:
            return k * dt
    raise AssertionError("never got there")


def test_lag_step_up_after_tau_up_and_down_after_tau_down(pelican):
    r = pelican.rotors
    h = 1e-3                                          # the plant step (1000 Hz)
    t_up = _time_to_fraction(r, 1.0, 6.0)
    t_down = _time_to_fraction(r, 6.0, 1.0)
    assert abs(t_up - r.motor_time_constant_up_s) <= h
    assert abs(t_down - r.motor_time_constant_down_s) <= h
    assert t_down > t_up + 5 * h                      # the two constants are not the same


def test_lag_chooses_the_constant_per_rotor(pelican):
    """Up while the command is above the thrust, down otherwise (the command as given: the
    vehicle's limits act once, in the failsafe, before the plant)."""
    r = pelican.rotors
    rm = RotorModel(r)
    rm.reset(np.full(4, 3.0))
    out = rm.over_step(np.array([5.0, 1.0, r.thrust_max_n, 0.0]), 2e-3)[2]
    up, down = math.exp(-2e-3 / 0.0125), math.exp(-2e-3 / 0.025)
    expected = [5.0 - 2.0 * up, 1.0 + 2.0 * down, r.thrust_max_n + (3.0 - r.thrust_max_n) * up,
                3.0 * down]
    np.testing.assert_allclose(out, expected, rtol=1e-14, atol=0)


def test_the_plant_lags_the_thrust_each_plant_step(pelican):
    from quadarm_sim.plant import Plant

    plant = Plant(pelican, 1000.0)
    plant.reset(np.zeros(3), np.zeros(3), np.zeros(5), rotor_thrust_n=np.full(4, 1.0))
    plant.step(np.full(4, 5.0), np.zeros(5), 0.004)               # 4 plant steps
    np.testing.assert_allclose(plant.rotors.thrust_n, 5.0 - 4.0 * math.exp(-0.004 / 0.0125),
                               rtol=1e-13)


# -- the allocation ---------------------------------------------------------------------

def _wrenches(rng, n: int):
    """Wrenches from hover-ish to far beyond what the Pelican's rotors give."""
    f_z = rng.uniform(-5.0, 35.0, n)
    mu_xy = rng.normal(scale=1.0, size=(n, 2)) * rng.choice([0.05, 0.5, 2.0], size=(n, 1))
    mu_z = rng.normal(scale=0.1, size=n) * rng.choice([0.1, 1.0, 5.0], size=n)
    return f_z, np.column_stack([mu_xy, mu_z])


@pytest.fixture(scope="module")
def allocated(pelican):
    """(f_z, mu, f, stage, saturated) of many random wrenches through the allocation."""
    alloc = RotorAllocation(pelican.rotors)
    rng = np.random.default_rng(20130625)
    f_z, mu = _wrenches(rng, 20000)
    out = []
    for fz, m in zip(f_z, mu):
        f = alloc(fz, m)
        out.append((fz, m, f, alloc.last_stage, alloc.last_saturated.copy()))
    return out


def test_allocation_keeps_every_rotor_within_the_limits(allocated, pelican):
    lo, hi = pelican.rotors.thrust_min_n, pelican.rotors.thrust_max_n
    f = np.array([a[2] for a in allocated])
    assert np.all(f >= lo - TOL) and np.all(f <= hi + TOL)
    stages = {a[3] for a in allocated}
    assert stages == {EXACT, YAW, THRUST, ROLL_PITCH}       # every step of the rule ran
    for _fz, _m, _f, stage, sat in allocated:
        assert sat.any() == (stage != EXACT)


def test_allocation_is_eq32_when_it_fits(allocated, pelican):
    alloc = RotorAllocation(pelican.rotors)
    n = 0
    for fz, m, f, stage, _sat in allocated:
        exact = alloc.N_inv @ np.concatenate([[fz], m])
        fits = np.all((exact >= 0.0) & (exact <= pelican.rotors.thrust_max_n))
        assert (stage == EXACT) == fits
        if fits:
            np.testing.assert_array_equal(f, exact)
            n += 1
    assert n > 1000


def test_allocation_gives_up_yaw_first(allocated, pelican):
    N = allocation_matrix(pelican.rotors.arm_length_m, pelican.rotors.drag_to_thrust_m)
    hi = pelican.rotors.thrust_max_n
    n = 0
    for fz, m, f, stage, _sat in allocated:
        if stage != YAW:
            continue
        w = N @ f
        np.testing.assert_allclose(w[:3], [fz, *m[:2]], atol=TOL, rtol=0)
        assert abs(w[3]) < abs(m[2]) and w[3] * m[2] >= 0.0      # less yaw, never reversed
        # the largest fraction that fits: a rotor is at a limit
        assert np.min(np.minimum(np.abs(f), np.abs(f - hi))) <= TOL
        n += int(w[3] != 0.0)
    assert n > 100                                # many with some yaw kept


def _roll_pitch_fits(alloc, f_z: float, mu_xy, lo: float, hi: float) -> bool:
    f = alloc.N_inv @ np.array([f_z, mu_xy[0], mu_xy[1], 0.0])
    return bool(np.all((f >= lo - 1e-12) & (f <= hi + 1e-12)))


def test_allocation_then_shifts_the_thrust_to_keep_roll_and_pitch(allocated, pelican):
    alloc = RotorAllocation(pelican.rotors)
    lo, hi = pelican.rotors.thrust_min_n, pelican.rotors.thrust_max_n
    n = 0
    for fz, m, f, stage, _sat in allocated:
        if stage != THRUST:
            continue
        w = alloc.N @ f
        np.testing.assert_allclose(w[1:3], m[:2], atol=TOL, rtol=0)     # roll, pitch kept
        assert not _roll_pitch_fits(alloc, fz, m[:2], lo, hi)           # they did not fit
        assert _roll_pitch_fits(alloc, w[0], m[:2], lo, hi)             # at the new f_z
        nearer = w[0] + math.copysign(1e-6, fz - w[0])                  # and no nearer one
        assert not _roll_pitch_fits(alloc, nearer, m[:2], lo, hi)
        assert abs(w[3]) <= abs(m[2]) + TOL and w[3] * m[2] >= -TOL   # yaw: only less
        n += 1
    assert n > 100


def test_allocation_scales_roll_and_pitch_only_when_no_thrust_fits(allocated, pelican):
    alloc = RotorAllocation(pelican.rotors)
    lo, hi = pelican.rotors.thrust_min_n, pelican.rotors.thrust_max_n
    n = 0
    for _fz, m, f, stage, _sat in allocated:
        if stage != ROLL_PITCH:
            continue
        w = alloc.N @ f
        scale = np.dot(w[1:3], m[:2]) / np.dot(m[:2], m[:2])
        assert 0.0 < scale < 1.0
        np.testing.assert_allclose(w[1:3], scale * m[:2], atol=TOL, rtol=0)   # one factor
        no_yaw = alloc.N_inv @ np.array([w[0], w[1], w[2], 0.0])
        assert no_yaw.min() == pytest.approx(lo, abs=TOL)         # the spread just fits
        assert no_yaw.max() == pytest.approx(hi, abs=TOL)
        n += 1
    assert n > 100


@pytest.mark.parametrize("limited", [True, False], ids=["paper", "unlimited"])
def test_paper_vehicle_allocation_is_eq32_unchanged(paper, limited):
    """Within the limits (+-100 N for the paper's vehicle) the allocation is eq. (32) as
    printed, bit for bit; a vehicle without limits always."""
    rotors = paper.rotors if limited else dataclasses.replace(
        paper.rotors, thrust_min_n=-1e9, thrust_max_n=1e9)
    alloc = RotorAllocation(rotors)
    N_inv = np.linalg.inv(allocation_matrix(rotors.arm_length_m, rotors.drag_to_thrust_m))
    rng = np.random.default_rng(7)
    for _ in range(500):
        f_z, mu = rng.uniform(-100.0, 200.0), rng.normal(scale=50.0, size=3)
        f = N_inv @ np.concatenate([[f_z], mu])
        if limited and np.abs(f).max() > 100.0:
            continue
        np.testing.assert_array_equal(alloc(f_z, mu), f)
        assert alloc.last_stage == EXACT and not alloc.last_saturated.any()


# -- rotor_saturated_s in flight ----------------------------------------------------------

def test_paper_vehicle_short_hop_reports_no_saturation():
    s = run_inproc(load_run_config(overrides={"scenario": "builtin:short_hop"}))
    assert s["stable"]
    assert s["rotor_saturated_s"] == [0.0] * 4 and s["rotor_limits_n"] == [-100.0, 100.0]
    assert "(limits -100.0 .. 100.0 N; saturated 0.00, 0.00, 0.00, 0.00 s)" in format_summary(s)


def test_pelican_short_hop_through_the_cli(tmp_path):
    summary, log = tmp_path / "s.json", tmp_path / "p.mcap"
    proc = subprocess.run([*CLI, "run", "--transport", "inproc", "--vehicle", "pelican",
                           "--scenario", "builtin:short_hop",
                           "--log", str(log), "--summary", str(summary)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    s = json.loads(summary.read_text())
    assert s["stable"] and s["config"]["gains_name"] == "pelican"     # the vehicle's profile
    assert s["config"]["vehicle"]["body"]["mass_kg"] == 1.0
    assert s["rotor_limits_n"] == [0.0, pytest.approx(F_MAX, abs=0.01)]
    sat = s["rotor_saturated_s"]
    assert len(sat) == 4 and all(0.0 <= v <= s["sim_time_s"] for v in sat)
    f = np.array([c.rotor_thrust_n for c in read_log(log).commands()])
    assert len(f) == 1000 and np.all(f >= 0.0) and np.all(f <= s["rotor_limits_n"][1])
    assert "(limits 0.0 .. 7.0 N; saturated " in proc.stdout


def test_saturated_time_is_the_ticks_of_saturated_commands(tmp_path, paper):
    """The paper's vehicle limited to [0, 10] N saturates on short_hop (it commands about
    -4 .. 15 N unlimited): the summary's time per rotor is the saturated logged commands'
    ticks, and every command is within the limits (the allocation)."""
    cfg = load_run_config(overrides={"scenario": "builtin:short_hop"})
    rotors = dataclasses.replace(paper.rotors, thrust_min_n=0.0, thrust_max_n=10.0)
    cfg = dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, rotors=rotors))
    recorder = FlightRecorder(tmp_path / "l.mcap", config_record(cfg), cfg.seed, "inproc")
    s = run_inproc(cfg, recorder=recorder)
    recorder.finish(s)
    assert s["stable"] and s["rotor_limits_n"] == [0.0, 10.0]
    dt = 1.0 / cfg.conditions.control_rate_hz
    rows = read_log(tmp_path / "l.mcap").topic(T.COMMANDS)
    f = np.array([d["rotor_thrust_n"] for _t, d in rows])
    assert len(f) == round(s["sim_time_s"] / dt)
    assert np.all(f >= -TOL) and np.all(f <= 10.0 + TOL)
    expected = ((f <= 1e-6) | (f >= 10.0 - 1e-6)).sum(axis=0) * dt
    assert np.all(expected > 0.0)                         # it does saturate: can fail
    np.testing.assert_allclose(s["rotor_saturated_s"], expected, rtol=0, atol=1e-9)
    line = next(x for x in format_summary(s).splitlines() if "rotor thrust" in x)
    assert "(limits 0.0 .. 10.0 N; saturated " in line
    assert ", ".join(f"{v:.2f}" for v in s["rotor_saturated_s"]) in line


# -- the pelican profile in flight ---------------------------------------------------------

def _fly_pelican(scenario: str, seed: int = 1, vehicle: str = "builtin:pelican") -> dict:
    return run_inproc(load_run_config(overrides={
        "vehicle": vehicle, "gains": "pelican", "scenario": scenario, "seed": seed}))


@pytest.mark.parametrize("scenario", ["paper_helix", "hover", "vertical_circle",
                                      "figure_eight", "reach_and_hold"])
def test_the_pelican_profile_flies_every_builtin_scenario(scenario):
    """Seed 1 here; seeds 1-5 of each are in docs/gains.md (tools/scenario_table.py)."""
    s = _fly_pelican(f"builtin:{scenario}")
    assert s["stable"], s["divergence_reason"]
    assert s["ee_pos_err_max_m"] <= 0.08 and s["ee_rot_err_max_rad"] <= 0.07
    assert 0.0 <= s["rotor_thrust_min_n"] and s["rotor_thrust_max_n"] <= F_MAX


def test_the_rotor_lag_lead_is_what_the_pelican_profile_adds(pelican):
    """Without the lead (rotor_lag_lead = false, all else the pelican profile) the paper
    task's peak EE error grows by more than a third (measured: 66 mm with, 103 mm for
    `default` without): the lead is doing the work docs/gains.md says it does."""
    cfg = load_run_config(overrides={"vehicle": "builtin:pelican", "gains": "pelican"})
    led = run_inproc(cfg)
    unled = run_inproc(dataclasses.replace(
        cfg, gains=dataclasses.replace(cfg.gains, rotor_lag_lead=False)))
    assert led["stable"] and unled["stable"]
    assert unled["ee_pos_err_max_m"] > 1.2 * led["ee_pos_err_max_m"]


def test_a_pelican_with_weak_rotors_flies_saturated_within_its_limits(tmp_path):
    """Rotors of 3.0 N (hover needs 2.70 N): the paper task saturates them for tenths of
    a second, the allocation keeps every command within [0, 3.0] N, and the flight holds."""
    text = PELICAN_VEHICLE_TOML.read_text()
    weak = tmp_path / "weak.toml"
    weak.write_text(text.replace(next(line for line in text.splitlines()
                                      if line.startswith("thrust_max_n")),
                                 "thrust_max_n = 3.0"))
    s = _fly_pelican("builtin:paper_helix", vehicle=str(weak))
    assert s["stable"] and s["rotor_limits_n"] == [0.0, 3.0]
    assert 0.0 <= s["rotor_thrust_min_n"] and s["rotor_thrust_max_n"] <= 3.0 + TOL
    assert min(s["rotor_saturated_s"]) > 0.05                 # every rotor saturates
    assert s["ee_pos_err_max_m"] <= 0.1


# -- --vehicle ---------------------------------------------------------------------------

def test_vehicle_option_maps_names_files_and_gains(tmp_path, monkeypatch):
    assert VEHICLES["paper"] == ("builtin:vehicle", None)
    assert vehicle_overrides("pelican", None) == {"vehicle": "builtin:pelican", "gains": "pelican"}
    assert vehicle_overrides("pelican", "default") == {"vehicle": "builtin:pelican",
                                                       "gains": "default"}
    assert vehicle_overrides("paper", None) == {"vehicle": "builtin:vehicle", "gains": None}
    assert vehicle_overrides(None, "table2") == {"gains": "table2"}
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.toml").write_text(PELICAN_VEHICLE_TOML.read_text())
    over = vehicle_overrides("mine.toml", "default")
    assert over == {"vehicle": str(tmp_path / "mine.toml"), "gains": "default"}
    cfg = load_run_config(overrides=over)
    assert cfg.vehicle == load_vehicle(PELICAN_VEHICLE_TOML)
    assert load_run_config(overrides=vehicle_overrides("paper", None)).vehicle == \
        load_vehicle(DEFAULT_VEHICLE_TOML)


def test_vehicle_option_on_every_command_and_passed_down():
    from quadarm_sitl.cli import build_parser

    parser = build_parser()
    for command in ("run", "sim", "controller", "bench"):
        args = parser.parse_args([command, "--vehicle", "pelican"])
        assert args.vehicle == "pelican", command
    args = parser.parse_args(["run", "--vehicle", "pelican", "--gains", "default"])
    argv = common_argv(args)
    assert argv[argv.index("--vehicle") + 1] == "pelican"
    assert argv[argv.index("--gains") + 1] == "default"
    assert "--vehicle" not in common_argv(parser.parse_args(["run"]))


def test_pelican_model_decisions_name_the_lag_and_limits():
    cfg = load_run_config(overrides=vehicle_overrides("pelican", "default"))
    text = model_decisions(cfg)["rotor_model"]
    assert text == ("first-order motor lag, time constant 0.0125 s rising, 0.025 s falling, "
                    "thrust per rotor in [0, 7.01296] N, at the hover share of the weight at "
                    "t = 0")


def test_a_flight_starts_at_rest_in_hover_with_the_rotors_at_the_weights_share(pelican):
    """With a motor lag, rotors starting from 0 N would first drop the vehicle (measured:
    a 50 mm EE transient on `hover` before this rule; 13 mm after)."""
    from quadarm_sim.plant import Plant
    plant = Plant(pelican)
    plant.reset([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0] * 5)
    share = pelican.total_mass_kg * pelican.gravity_m_s2 / 4.0
    np.testing.assert_allclose(plant.truth().rotor_thrust_n, np.full(4, share), rtol=1e-15)
