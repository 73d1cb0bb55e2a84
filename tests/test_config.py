"""Configuration: the defaults carry the paper's values; bad input stops with the field's name."""

from __future__ import annotations

import copy
import math
import re

from dataclasses import asdict

import pytest

from quadarm_sim.tomlcheck import ConfigError, load_toml
from quadarm_sim.vehicle import DEFAULT_VEHICLE_TOML, load_vehicle, vehicle_from_dict
from quadarm_sitl import config as cfg
from quadarm_sitl.config import (config_record, load_conditions, load_gains, load_run_config,
                                 load_scenario, model_decisions)


@pytest.fixture
def vehicle_data():
    return copy.deepcopy(load_toml(DEFAULT_VEHICLE_TOML))


def write(path, text):
    path.write_text(text)
    return path


# --------------------------------------------------------------------------------------
# Defaults

def test_config_error_is_the_same_class_everywhere():
    assert cfg.ConfigError is ConfigError
    assert issubclass(ConfigError, ValueError)


def test_delay_tolerant_profile_is_default_with_a_slower_attitude_loop():
    fast, slow = asdict(load_gains("default")), asdict(load_gains("delay_tolerant"))
    changed = {k for k in fast if fast[k] != slow[k]}
    assert changed == {"pitch_kp", "pitch_kv", "roll_kp", "roll_kv"}
    assert (slow["pitch_kp"], slow["pitch_kv"]) == (slow["roll_kp"], slow["roll_kv"]) == (15.0, 6.0)


def test_table2_profile_is_the_paper_exactly():
    g = load_gains("table2")
    assert (g.position_kp, g.position_kv) == (15.0, 2.5)
    assert (g.arm_kp, g.arm_kv) == (20.0, 5.0)
    assert (g.yaw_kp, g.yaw_kv) == (10.0, 5.0)
    assert (g.pitch_kp, g.pitch_kv) == (10.0, 5.0)
    assert (g.roll_kp, g.roll_kv) == (12.5, 5.0)
    assert g.clik_gain == 50.0
    # The printed controller: no additions.
    assert g.clik_sigma_filter_tau_s == 0.0
    assert g.clik_sigma_rate is True
    assert g.reference_accel_tau_s == 0.0
    assert g.attitude_feedforward_tau_s == 0.0


def test_default_run_config_loads():
    run = load_run_config()
    assert run.gains_name == "default"
    assert run.conditions_name == "paper"
    assert run.seed == 1
    assert run.plant_rate_hz == 250.0          # one RK4 step a control tick (the default)
    assert run.gains == load_gains("default")
    assert run.gains.clik_gain == 50.0
    c = run.conditions
    assert (c.control_rate_hz, c.pose_rate_hz, c.joint_rate_hz) == (250.0, 25.0, 250.0)
    assert c.sensor_noise is True and c.inertia_scale == 0.9 and c.scale_gravity is False
    assert run.ticks_per(c.pose_rate_hz) == 10 and run.ticks_per(c.joint_rate_hz) == 1
    assert run.vehicle == load_vehicle()
    assert run.scenario == load_scenario()
    d = run.divergence
    assert (d.ee_pos_err_m, d.ee_rot_err_rad, d.tilt_rad, d.speed_m_s) == (0.5, 1.0, 1.2, 20.0)
    assert set(run.to_dict()) >= {"vehicle", "scenario", "gains", "conditions", "seed"}
    assert "model_decisions" not in run.to_dict()          # data; the words: config_record
    assert config_record(run)["model_decisions"] == model_decisions(run)


def test_default_vehicle_has_the_papers_values():
    v = load_vehicle()
    assert v.body.mass_kg == 2.0
    assert v.body.inertia_diag_kg_m2 == (1.24, 1.24, 2.48)
    assert v.rotors.arm_length_m == 0.25
    assert v.rotors.drag_to_thrust_m == pytest.approx(0.025, rel=1e-12)
    assert v.arm.link_mass_kg == (0.080, 0.010, 0.006, 0.002, 0.0015)
    assert v.arm.link_inertia_kg_m2 == (1.04e-4, 2.27e-4, 4.56e-5, 7.18e-5, 2.90e-6)
    assert [row[2] for row in v.arm.dh] == [0.0, 0.150, 0.088, 0.0, 0.0]
    assert [row[0] for row in v.arm.dh] == [0.0, 0.0, 0.0, 0.0, 0.018]
    assert [row[3] for row in v.arm.dh] == pytest.approx([-math.pi / 2, math.pi / 2, 0.0,
                                                          -math.pi / 2, 0.0])
    assert v.arm.joint_torque_limit_nm == 0.15
    assert v.gravity_m_s2 == 9.81
    assert v.total_mass_kg == pytest.approx(2.0995)


def test_paper_helix_scenario():
    s = load_scenario()
    assert s.duration_s == 36.0
    t = s.trajectory
    assert (t.type, t.time_law, t.move_duration_s, t.radius_m, t.turns) == \
        ("helix", "quintic", 31.0, 1.5, 2.5)
    assert t.pitch_m_per_turn == pytest.approx(math.pi / 2)
    assert t.ee_euler_change_rad == pytest.approx((math.pi / 4,) * 3)


# --------------------------------------------------------------------------------------
# Vehicle

def test_vehicle_negative_mass_names_field(vehicle_data):
    vehicle_data["body"]["mass_kg"] = -1.0
    with pytest.raises(ConfigError, match=r"vehicle\.body\.mass_kg"):
        vehicle_from_dict(vehicle_data)


def test_vehicle_zero_mass_rejected(vehicle_data):
    vehicle_data["body"]["mass_kg"] = 0.0
    with pytest.raises(ConfigError, match=r"vehicle\.body\.mass_kg: 0\.0 out of range \(0\.0"):
        vehicle_from_dict(vehicle_data)


def test_vehicle_misspelt_optional_key_is_unknown_field(vehicle_data):
    vehicle_data["rotors"]["motor_time_constant"] = 0.02       # for motor_time_constant_s
    with pytest.raises(ConfigError, match=r"unknown field.*vehicle\.rotors\.motor_time_constant\b"):
        vehicle_from_dict(vehicle_data)


def test_vehicle_misspelt_required_key(vehicle_data):
    vehicle_data["body"]["mass"] = vehicle_data["body"].pop("mass_kg")
    with pytest.raises(ConfigError, match=r"vehicle\.body\.mass_kg: missing"):
        vehicle_from_dict(vehicle_data)


def test_vehicle_misspelt_table_is_unknown_field(vehicle_data):
    vehicle_data["gravty"] = vehicle_data.pop("gravity")
    with pytest.raises(ConfigError, match=r"unknown field.*vehicle\.gravty"):
        vehicle_from_dict(vehicle_data)


def test_vehicle_dh_shape_and_types(vehicle_data):
    bad = copy.deepcopy(vehicle_data)
    bad["arm"]["dh"] = bad["arm"]["dh"][:4]
    with pytest.raises(ConfigError, match=r"vehicle\.arm\.dh: must be 5 rows of 4"):
        vehicle_from_dict(bad)
    bad = copy.deepcopy(vehicle_data)
    bad["arm"]["dh"][2] = [0.0, 0.0, "0.088", 0.0]
    with pytest.raises(ConfigError, match=r"vehicle\.arm\.dh\.2\[2\]"):
        vehicle_from_dict(bad)
    bad = copy.deepcopy(vehicle_data)
    bad["arm"]["link_mass_kg"] = [0.08, 0.01, 0.006, 0.002]
    with pytest.raises(ConfigError, match=r"vehicle\.arm\.link_mass_kg: must be a list of 5"):
        vehicle_from_dict(bad)


def test_vehicle_other_ranges(vehicle_data):
    cases = [
        (("body", "inertia_diag_kg_m2"), [1.0, -1.0, 1.0], r"vehicle\.body\.inertia_diag_kg_m2\[1\]"),
        (("rotors", "thrust_min_n"), 2e9, r"vehicle\.rotors\.thrust_min_n: must be below"),
        (("rotors", "arm_length_m"), True, r"vehicle\.rotors\.arm_length_m: must be a number"),
        (("rotors", "motor_time_constant_up_s"), -0.1, r"vehicle\.rotors\.motor_time_constant_up_s"),
        (("arm", "joint_torque_limit_nm"), 0.0,
         r"vehicle\.arm\.joint_torque_limit_nm: 0\.0 out of range"),
        (("sensors", "position_noise_std_m"), -1e-3, r"vehicle\.sensors\.position_noise_std_m"),
        (("gravity", "g_m_s2"), float("nan"), r"vehicle\.gravity\.g_m_s2"),
        (("arm", "joint_limit_rad"), 7.0, r"vehicle\.arm\.joint_limit_rad"),
    ]
    for (table, key), value, pattern in cases:
        data = copy.deepcopy(vehicle_data)
        data[table][key] = value
        with pytest.raises(ConfigError, match=pattern):
            vehicle_from_dict(data)


def test_sensor_rates_have_one_source_the_conditions(vehicle_data, tmp_path):
    """The rates are the conditions' (conditions.toml), not the vehicle file's: a vehicle
    file that sets one is refused, saying where rates live."""
    assert {"pose_rate_hz", "joint_rate_hz"}.isdisjoint(vehicle_data["sensors"])
    assert not hasattr(load_vehicle().sensors, "pose_rate_hz")
    for key in ("pose_rate_hz", "joint_rate_hz"):
        data = copy.deepcopy(vehicle_data)
        data["sensors"][key] = 50.0
        with pytest.raises(ConfigError, match=rf"vehicle\.sensors\.{key}: not a vehicle field: "
                           rf"the sensor rates are set per conditions \({key} in "
                           r"quadarm_sitl/data/conditions\.toml"):
            vehicle_from_dict(data)
    # What sets the rate of a run: its conditions entry.
    write(tmp_path / "cond.toml", CONDITIONS.format(pose=50.0, joint=125.0, scale=1.0))
    run = load_run_config(write(tmp_path / "run.toml",
                                'conditions_file = "cond.toml"\nconditions = "c"\n'))
    assert (run.conditions.pose_rate_hz, run.conditions.joint_rate_hz) == (50.0, 125.0)
    assert run.ticks_per(run.conditions.pose_rate_hz) == 5


def test_joint_torque_limit_is_the_vehicles_and_must_fit_the_joint_bus(vehicle_data):
    """One limit, stated once (vehicle.toml): checked on load against the DBC's torque
    signals, so that the simulator's saturation to it can act on torques from the wire."""
    from quadarm_iface.joint_bus import torque_range_nm

    lo, hi = torque_range_nm()
    assert (lo, hi) == (-0.16777216, 0.16777214)          # 24-bit signed, 2e-8 N m per bit
    limit = load_vehicle().arm.joint_torque_limit_nm
    assert 0.0182 * 5 < limit < hi          # room above the paper task's 0.018 N m, below the bus
    for too_big in (1.0, 0.1678, 1e9):
        data = copy.deepcopy(vehicle_data)
        data["arm"]["joint_torque_limit_nm"] = too_big
        with pytest.raises(ConfigError, match=(
                rf"vehicle\.arm\.joint_torque_limit_nm: {re.escape(repr(too_big))} N m is "
                r"beyond what the joint bus carries \(\[-0\.16777216, 0\.16777214\] N m, "
                r"the Tau signals of firmware_iface/joint_bus\.dbc\): set at most 0\.16777214")):
            vehicle_from_dict(data)
    data = copy.deepcopy(vehicle_data)
    data["arm"]["joint_torque_limit_nm"] = hi                  # the whole range: accepted
    assert vehicle_from_dict(data).arm.joint_torque_limit_nm == hi
    del data["arm"]["joint_torque_limit_nm"]                   # no default elsewhere
    with pytest.raises(ConfigError, match=r"vehicle\.arm\.joint_torque_limit_nm: missing"):
        vehicle_from_dict(data)


def test_vehicle_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_vehicle(tmp_path / "nope.toml")
    bad = write(tmp_path / "bad.toml", "[body\nmass_kg = 2\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(bad)


# --------------------------------------------------------------------------------------
# Run file

def test_run_negative_seed_names_field(tmp_path):
    path = write(tmp_path / "run.toml", "seed = -1\n")
    with pytest.raises(ConfigError, match=r"run\.seed: -1 out of range"):
        load_run_config(path)


def test_run_seed_must_be_integer(tmp_path):
    path = write(tmp_path / "run.toml", "seed = 1.5\n")
    with pytest.raises(ConfigError, match=r"run\.seed: must be an integer"):
        load_run_config(path)


def test_run_override_is_checked():
    with pytest.raises(ConfigError, match=r"run\.seed"):
        load_run_config(overrides={"seed": -3})
    assert load_run_config(overrides={"seed": 7, "gains": None}).seed == 7


def test_run_misspelt_key_is_unknown_field(tmp_path):
    path = write(tmp_path / "run.toml", "sed = 3\n")
    with pytest.raises(ConfigError, match=r"unknown field.*run\.sed"):
        load_run_config(path)
    path = write(tmp_path / "run2.toml", "[divergence]\ntilt = 0.5\n")
    with pytest.raises(ConfigError, match=r"unknown field.*run\.divergence\.tilt"):
        load_run_config(path)


def test_run_divergence_range(tmp_path):
    path = write(tmp_path / "run.toml", "[divergence]\ntilt_rad = 2.0\n")
    with pytest.raises(ConfigError, match=r"run\.divergence\.tilt_rad"):
        load_run_config(path)


def test_run_missing_gains_profile(tmp_path):
    path = write(tmp_path / "run.toml", 'gains = "tabel2"\n')
    with pytest.raises(ConfigError, match=r"gains: no profile 'tabel2'.*table2"):
        load_run_config(path)
    with pytest.raises(ConfigError, match=r"no profile 'nope'"):
        load_gains("nope")


def test_run_unknown_builtin(tmp_path):
    path = write(tmp_path / "run.toml", 'scenario = "builtin:paper_helics"\n')
    with pytest.raises(ConfigError, match=r"unknown builtin 'builtin:paper_helics'"):
        load_run_config(path)


def test_run_plant_rate_must_be_multiple_of_control_rate(tmp_path):
    path = write(tmp_path / "run.toml", "plant_rate_hz = 1100.0\n")
    with pytest.raises(ConfigError, match=r"run\.plant_rate_hz"):
        load_run_config(path)


def test_run_relative_paths_resolve_against_run_file(tmp_path):
    gains_text = (cfg.BUILTIN["gains"]).read_text()
    write(tmp_path / "my_gains.toml", gains_text)
    path = write(tmp_path / "run.toml", 'gains_file = "my_gains.toml"\ngains = "table2"\n')
    run = load_run_config(path)
    assert run.gains == load_gains("table2")


def test_model_decisions_describe_the_run_flown(tmp_path):
    """config.model_decisions is built from the run: its scenario, conditions, vehicle and
    plant rate (not the paper's helix whatever flew)."""
    paper = model_decisions(load_run_config())
    assert paper["task"].startswith("paper_helix: helix about world z, 2.5 turns")
    assert "radius 1.5 m" in paper["task"] and "31 s on a quintic" in paper["task"]
    assert "then 5 s hover (36 s in all)" in paper["task"]
    assert paper["sensor_hold"].startswith("25 Hz pose and 250 Hz joints")
    assert paper["inertia_scaling"] == "M and C xi_dot scaled by 0.9, gravity exact"
    assert paper["joint_torque_limit"].startswith("+-0.15 N m")
    assert paper["plant_integrator"].endswith("fixed step 4 ms, one step a control tick")
    hop = model_decisions(load_run_config(overrides={"scenario": "builtin:short_hop"}))
    assert hop["task"].startswith("short_hop: helix about world z, 0.25 turns")
    assert "2.5 turns" not in hop["task"] and "radius 0.3 m" in hop["task"]
    assert "then 1 s hover (4 s in all)" in hop["task"]
    ideal = model_decisions(load_run_config(overrides={"conditions": "ideal"}))
    assert ideal["sensor_hold"].startswith("1000 Hz pose and 1000 Hz joints")
    assert ideal["noise"].startswith("none") and "scaled by 1," in ideal["inertia_scaling"]
    write(tmp_path / "wp.toml", SCENARIO.format(waypoints="[[3.0, 0.1, 0, 0, 0, 0, 0]]"))
    vehicle = load_toml(DEFAULT_VEHICLE_TOML)
    vehicle["arm"]["joint_torque_limit_nm"] = 0.1
    vehicle["rotors"].update(motor_time_constant_up_s=0.02, motor_time_constant_down_s=0.02,
                             thrust_min_n=0.0, thrust_max_n=12.0)
    write(tmp_path / "vehicle.toml", "\n".join(
        [f"[{name}]\n" + "\n".join(f"{k} = {v!r}" for k, v in table.items())
         for name, table in vehicle.items()]) + "\n")
    run = load_run_config(write(tmp_path / "run.toml", 'scenario = "wp.toml"\n'
                                'vehicle = "vehicle.toml"\nplant_rate_hz = 2000.0\n'))
    other = model_decisions(run)
    assert other["task"] == ("wp: 1 waypoint(s) (EE offsets from its start pose), 2 s on a "
                             "min_jerk time law from t = 1 s, then 7 s hover (10 s in all)")
    assert other["joint_torque_limit"].startswith("+-0.1 N m")
    assert other["rotor_model"] == ("first-order motor lag, time constant 0.02 s, thrust per "
                                    "rotor in [0, 12] N, at the hover share of the weight at t = 0")
    assert other["plant_integrator"].endswith("fixed step 0.5 ms")
    assert set(other) == set(paper)


def test_config_package_modules_are_short_and_export_the_old_names():
    from pathlib import Path

    for path in Path(cfg.__file__).parent.glob("*.py"):
        assert len(path.read_text().splitlines()) <= 250, path.name
    for name in ("BUILTIN", "DATA", "Conditions", "ConfigError", "Divergence", "Gains",
                 "RunConfig", "Scenario", "Trajectory", "WireConfig", "Faults",
                 "check_instance", "gains_from_table", "load_conditions", "load_gains",
                 "load_run_config", "load_scenario", "source_name", "model_decisions"):
        assert hasattr(cfg, name), name


# --------------------------------------------------------------------------------------
# Gains

def _gains_text(**changes):
    text = cfg.BUILTIN["gains"].read_text()
    section = text[text.index("[table2]"):text.index("[default]")]
    for key, value in changes.items():
        if value is None:
            section = re.sub(rf"^{key} = .*\n", "", section, flags=re.M)
        else:
            section = re.sub(rf"^{key} = [^#\n]*", f"{key} = {value} ", section, flags=re.M)
    return section


def test_gains_field_errors(tmp_path):
    cases = [
        ({"arm_kv": None}, r"gains\.table2\.arm_kv: missing"),
        ({"clik_gain": "0.0"}, r"gains\.table2\.clik_gain: 0\.0 out of range"),
        ({"roll_kp": "-1.0"}, r"gains\.table2\.roll_kp"),
        ({"clik_sigma_rate": "1"}, r"gains\.table2\.clik_sigma_rate: must be true or false"),
        ({"velocity_filter_tau_s": "0.0"}, r"gains\.table2\.velocity_filter_tau_s"),
    ]
    for i, (changes, pattern) in enumerate(cases):
        path = write(tmp_path / f"gains{i}.toml", _gains_text(**changes))
        with pytest.raises(ConfigError, match=pattern):
            load_gains("table2", path)
    path = write(tmp_path / "extra.toml", _gains_text() + "arm_kd = 1.0\n")
    with pytest.raises(ConfigError, match=r"unknown field.*gains\.table2\.arm_kd"):
        load_gains("table2", path)
    assert load_gains("table2", write(tmp_path / "ok.toml", _gains_text())) == load_gains("table2")


# --------------------------------------------------------------------------------------
# Conditions

CONDITIONS = """
[c]
control_rate_hz = 250.0
pose_rate_hz = {pose}
joint_rate_hz = {joint}
sensor_noise = false
inertia_scale = {scale}
"""


def test_conditions_rate_must_divide_control_rate(tmp_path):
    path = write(tmp_path / "c.toml", CONDITIONS.format(pose=30.0, joint=250.0, scale=1.0))
    with pytest.raises(ConfigError, match=r"conditions\.c\.pose_rate_hz: must divide control_rate_hz"):
        load_conditions("c", path)
    path = write(tmp_path / "c2.toml", CONDITIONS.format(pose=25.0, joint=500.0, scale=1.0))
    with pytest.raises(ConfigError, match=r"conditions\.c\.joint_rate_hz: must divide"):
        load_conditions("c", path)
    c = load_conditions("c", write(tmp_path / "ok.toml", CONDITIONS.format(pose=50.0, joint=125.0, scale=1.0)))
    assert (c.pose_rate_hz, c.joint_rate_hz, c.scale_gravity) == (50.0, 125.0, False)


def test_conditions_ranges_and_names(tmp_path):
    path = write(tmp_path / "c.toml", CONDITIONS.format(pose=25.0, joint=250.0, scale=0.0))
    with pytest.raises(ConfigError, match=r"conditions\.c\.inertia_scale"):
        load_conditions("c", path)
    with pytest.raises(ConfigError, match=r"conditions: no entry 'd'"):
        load_conditions("d", path)


def test_run_conditions_rate_error_reaches_caller(tmp_path):
    write(tmp_path / "cond.toml", CONDITIONS.format(pose=30.0, joint=250.0, scale=1.0))
    path = write(tmp_path / "run.toml", 'conditions_file = "cond.toml"\nconditions = "c"\n')
    with pytest.raises(ConfigError, match=r"conditions\.c\.pose_rate_hz"):
        load_run_config(path)


# --------------------------------------------------------------------------------------
# Scenarios

SCENARIO = """
name = "wp"
duration_s = 10.0

[initial]
p_world_m = [0.0, 0.0, 1.0]
euler_zyx_rad = [0.0, 0.0, 0.0]
q_joint_rad = [-1.5707963267948966, -1.5707963267948966, 1.5707963267948966, 0.0, 0.0]

[trajectory]
type = "waypoints"
start_s = 1.0
waypoints = {waypoints}
"""


def test_scenario_waypoints_ok(tmp_path):
    path = write(tmp_path / "s.toml", SCENARIO.format(
        waypoints="[[3.0, 0.1, 0, 0, 0, 0, 0], [6.0, 0.1, 0.2, 0, 0, 0, 0]]"))
    s = load_scenario(path)
    assert s.trajectory.type == "waypoints"
    assert s.trajectory.move_duration_s == 5.0
    assert s.trajectory.waypoints == ((3.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0),
                                      (6.0, 0.1, 0.2, 0.0, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("waypoints, pattern", [
    ("[]", r"scenario\.trajectory\.waypoints: must be a list of rows"),
    ("3.0", r"scenario\.trajectory\.waypoints: must be a list of rows"),
    ("[[3.0, 0.1, 0, 0, 0, 0]]", r"scenario\.trajectory\.waypoints\.0: must be a list of 7"),
    ("[[3.0, 0, 0, 0, 0, 0, 0], [2.0, 0, 0, 0, 0, 0, 0]]",
     r"scenario\.trajectory\.waypoints\.1: t_s 2 is not after the row before's 3: times "
     r"must increase"),
    ("[[0.5, 0, 0, 0, 0, 0, 0]]",
     r"scenario\.trajectory\.waypoints\.0: t_s 0\.5 is not after start_s \(1\)"),
    ("[[3.0, 0, 0, 0, 0, 0, 0], [3.0, 0, 0, 0, 0, 0, 0]]",
     r"scenario\.trajectory\.waypoints\.1: .* times must increase"),
    ("[[12.0, 0, 0, 0, 0, 0, 0]]",
     r"waypoints\.0: t_s 12 is after duration_s \(10\)"),
    # degrees where radians belong (a square with yaw): the row named, radians suggested
    ("[[3.0, 0.3, 0, 0, 90, 0, 0], [6.0, 0.3, 0.3, 0, 180, 0, 0]]",
     r"waypoints\.0: dyaw_rad 90 is 90 rad from the waypoint before \(0\): consecutive "
     r"waypoints must be less than pi apart .* 90 degrees is 1\.571 rad"),
    ("[[3.0, 0.3, 0, 0, 1.5708, 0, 0], [6.0, 0.3, 0.3, 0, 4.8, 0, 0]]",
     r"waypoints\.1: dyaw_rad 4\.8 is 3\.229 rad from the waypoint before \(1\.5708\)"),
    ("[[3.0, 0, 0, 0, 0, 0, -3.2]]", r"waypoints\.0: droll_rad -3\.2 is 3\.2 rad"),
    ('[[3.0, "x", 0, 0, 0, 0, 0]]', r"scenario\.trajectory\.waypoints\.0\[1\]"),
])
def test_scenario_bad_waypoints(tmp_path, waypoints, pattern):
    path = write(tmp_path / "s.toml", SCENARIO.format(waypoints=waypoints))
    with pytest.raises(ConfigError, match=pattern):
        load_scenario(path)


def test_scenario_other_fields(tmp_path):
    good = SCENARIO.format(waypoints="[[3.0, 0, 0, 0, 0, 0, 0]]")
    cases = [
        (good.replace('type = "waypoints"', 'type = "spiral"'), r"scenario\.trajectory\.type: 'spiral'"),
        (good.replace("start_s = 1.0", "start_s = 11.0"), r"scenario\.trajectory\.start_s"),
        (good.replace("duration_s = 10.0", "duration_s = 0.0"), r"scenario\.duration_s"),
        (good.replace("euler_zyx_rad = [0.0, 0.0, 0.0]", "euler_zyx_rad = [0.0, 4.0, 0.0]"),
         r"scenario\.initial\.euler_zyx_rad\[1\]"),
        (good.replace("q_joint_rad = [", "q_joint_rad = [0.0, "), r"scenario\.initial\.q_joint_rad: must be a list of 5"),
        (good + 'time_law = "cubic"\n', r"scenario\.trajectory\.time_law: 'cubic'"),
        (good + "move_duration_s = 3.0\n", r"unknown field.*scenario\.trajectory\.move_duration_s"),
        (good.replace('name = "wp"', 'name = "wp"\nduraton_s = 3.0'), r"unknown field.*scenario\.duraton_s"),
        (good.replace("waypoints = ", "waypionts = "),
         r"scenario\.trajectory\.waypoints: missing \(required\); the file has "
         r"scenario\.trajectory\.waypionts: misspelt\?"),
    ]
    for i, (text, pattern) in enumerate(cases):
        path = write(tmp_path / f"s{i}.toml", text)
        with pytest.raises(ConfigError, match=pattern):
            load_scenario(path)


def test_run_bad_scenario_file_reaches_caller(tmp_path):
    write(tmp_path / "s.toml", SCENARIO.format(waypoints="[[0.5, 0, 0, 0, 0, 0, 0]]"))
    path = write(tmp_path / "run.toml", 'scenario = "s.toml"\n')
    with pytest.raises(ConfigError, match=r"scenario\.trajectory\.waypoints"):
        load_run_config(path)


@pytest.mark.parametrize("line, field", [
    ("sim_port = 70000", "run.wire.sim_port"),
    ('can_group = "10.0.0.1"', "run.wire.can_group"),
    ('can_interface = "slcan"', "run.wire.can_interface"),
    ("controller_component_id = 0", "run.wire.controller_component_id"),
    ("stale_after_s = 0", "run.wire.stale_after_s"),
    ("lockstep_timeot_s = 0.1", "run.wire.lockstep_timeot_s"),
])
def test_bad_wire_configuration_names_the_field(tmp_path, line, field):
    cfg = tmp_path / "run.toml"
    cfg.write_text(f"[wire]\n{line}\n")
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_run_config(cfg)


def test_instance_shifts_ports_channel_and_group():
    wire = load_run_config().wire
    w2 = wire.for_instance(2)
    assert (w2.sim_port, w2.controller_port) == (wire.sim_port + 20, wire.controller_port + 20)
    assert w2.can_channel == "vcan2" and w2.can_group == "239.74.163.4"
    assert w2.can_port == wire.can_port + 2 and w2.gcs_port == 0
