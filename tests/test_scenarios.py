"""Scenarios: the file format of docs/scenarios.md, the built-in scenarios, and the smooth
law through waypoints, tested numerically (continuity at every waypoint, waypoints hit
exactly, derivatives against finite differences) and flown."""

import json
import math
import tomllib

import numpy as np
import pytest

from quadarm_sitl.config import BUILTIN, ConfigError, load_run_config, load_scenario
from quadarm_sitl.config.files import BUILTIN_SCENARIOS
from quadarm_sitl.flight.inproc import run_inproc
from quadarm_sitl.flight.trajectory import DesiredTrajectory, time_law

Q0 = "[-1.5707963267948966, -1.5707963267948966, 1.5707963267948966, 0.0, 0.0]"
# A user's scenario, written from docs/scenarios.md alone: a 0.4 m square in the horizontal
# plane through four waypoints, the EE yaw turning a quarter turn at each corner; no
# time_law given (waypoints default to the minimum-jerk spline).
SQUARE = f"""
name = "square"
duration_s = 22.0

[initial]
p_world_m = [0.0, 0.0, 1.0]
euler_zyx_rad = [0.0, 0.0, 0.0]
q_joint_rad = {Q0}

[trajectory]
type = "waypoints"
start_s = 1.0
waypoints = [
    [5.0, 0.4, 0.0, 0.0, 0.3927, 0.0, 0.0],
    [9.0, 0.4, 0.4, 0.0, 0.7854, 0.0, 0.0],
    [13.0, 0.0, 0.4, 0.0, 1.1781, 0.0, 0.0],
    [17.0, 0.0, 0.0, 0.0, 1.5708, 0.0, 0.0],
]
"""
START = np.array([0.1, -0.2, 0.8, 0.05, 0.0, 0.0])     # an EE start pose [p, ZYX]


def reference(path) -> DesiredTrajectory:
    return DesiredTrajectory(load_scenario(path).trajectory, START[:3], START[3:])


@pytest.fixture
def square(tmp_path):
    path = tmp_path / "square.toml"
    path.write_text(SQUARE)
    return path


# Jumps at a waypoint, measured across +-EPS about it: a continuous quantity changes by at
# most (its rate) x 2 EPS there; a step in velocity or acceleration would show as the step.
EPS = 1e-6
CONTINUITY_BOUND = 1e-4     # m/s, m/s^2 (rad likewise): 1e-4 of the square's accelerations


def test_the_square_uses_the_smooth_law_and_hits_every_waypoint_exactly(square):
    s = load_scenario(square)
    assert s.trajectory.time_law == "min_jerk"
    ref = reference(square)
    for row in s.trajectory.waypoints:
        x, _ = ref(row[0])
        np.testing.assert_allclose(x, START + np.array(row[1:]), rtol=0, atol=1e-12)
    x, x_dot = ref(s.trajectory.start_s)
    np.testing.assert_allclose(x, START, atol=1e-15)
    assert np.all(x_dot == 0)


def test_the_square_is_continuous_in_velocity_and_acceleration_at_every_waypoint(square):
    s = load_scenario(square)
    ref = reference(square)
    times = [s.trajectory.start_s] + [row[0] for row in s.trajectory.waypoints]
    for t in times:
        v_before, v_after = ref(t - EPS)[1], ref(t + EPS)[1]
        a_before, a_after = ref.acceleration(t - EPS), ref.acceleration(t + EPS)
        assert np.max(np.abs(v_after - v_before)) < CONTINUITY_BOUND, t
        assert np.max(np.abs(a_after - a_before)) < CONTINUITY_BOUND, t
    # it moves through the corners (not a stop at each, as the quintic law does)...
    for t in times[1:-1]:
        assert np.linalg.norm(ref(t)[1][:3]) > 0.05
    # ...and is at rest at both ends
    for t in (times[0], times[-1]):
        assert np.max(np.abs(ref(t)[1])) < 1e-12 and np.max(np.abs(ref.acceleration(t))) < 1e-12


def test_the_square_sampled_at_the_plant_rate_has_no_jump_in_its_finite_differences(square):
    """Sampled at 1 kHz, the second difference of the position (the acceleration a
    controller differentiating the reference would see) changes between neighbouring
    samples by at most jerk x dt: no waypoint stands out."""
    ref = reference(square)
    dt = 1e-3
    t = np.arange(0.0, 22.0, dt)
    x = np.array([ref(ti)[0] for ti in t])
    acc = np.diff(x, 2, axis=0) / dt ** 2
    # m/s^3, rad/s^3: the square's jerk peaks at 0.13; a step of 1 mm/s^2 in the
    # acceleration would show as 1e-3, five times the bound x dt
    jerk_bound = 0.2
    assert np.max(np.abs(np.diff(acc, axis=0))) <= jerk_bound * dt


def test_each_derivative_matches_finite_differences_of_the_one_below(square):
    """Velocity, acceleration, jerk and snap of the same reference, each against a central
    difference of the derivative one order below (the last two to looser bounds: a
    difference of a difference's worth of rounding)."""
    h = 1e-5
    for path in (square, BUILTIN["figure_eight"], BUILTIN["vertical_circle"],
                 BUILTIN["paper_helix"], BUILTIN["reach_and_hold"]):
        ref = reference(path)

        def orders(t):
            x, v = ref(t)
            return (x, v, ref.acceleration(t), *ref.jerk_and_snap(t))

        for t in np.linspace(0.3, load_scenario(path).duration_s - 0.3, 41):
            here, ahead, behind = orders(t), orders(t + h), orders(t - h)
            for n, atol in ((1, 1e-7), (2, 1e-7), (3, 1e-6), (4, 1e-5)):
                fd = (ahead[n - 1] - behind[n - 1]) / (2 * h)
                np.testing.assert_allclose(here[n], fd, rtol=0, atol=atol, err_msg=f"order {n}")


def test_a_repeated_waypoint_is_a_hold_at_rest():
    ref = reference(BUILTIN["reach_and_hold"])
    target = START + np.array([0.2, 0.0, -0.3, 0.0, 0.0, 0.0])
    for t in np.linspace(5.0, 10.0, 11):
        x, x_dot = ref(t)
        np.testing.assert_allclose(x, target, atol=1e-12)
        assert np.max(np.abs(x_dot)) < 1e-12 and np.max(np.abs(ref.acceleration(t))) < 1e-12
    assert np.linalg.norm(ref(7.5 + 4.0)[1]) > 0.01        # and moves again after


def test_one_waypoint_on_the_min_jerk_law_is_the_quintic_law(tmp_path):
    path = tmp_path / "one.toml"
    path.write_text(SQUARE[:SQUARE.index("waypoints = [")]
                    + "waypoints = [[5.0, 0.4, 0.0, 0.0, 0.3927, 0.0, 0.0]]\n")
    ref = reference(path)
    step = np.array([0.4, 0.0, 0.0, 0.3927, 0.0, 0.0])
    for t in np.linspace(1.0, 5.0, 17):
        s, ds, dds, *_ = time_law("quintic", (t - 1.0) / 4.0)
        np.testing.assert_allclose(ref(t)[0], START + step * s, atol=1e-12)
        np.testing.assert_allclose(ref(t)[1], step * ds / 4.0, atol=1e-12)
        np.testing.assert_allclose(ref.acceleration(t), step * dds / 16.0, atol=1e-12)


def test_the_vertical_circle_stays_in_its_vertical_plane_and_closes():
    s = load_scenario(BUILTIN["vertical_circle"])
    ref = reference(BUILTIN["vertical_circle"])
    centre = START[:3] - 0.5 * np.array([1.0, 0.0, 0.0])
    for t in np.linspace(0.0, s.duration_s, 101):
        p = ref(t)[0][:3]
        assert abs(p[1] - START[1]) < 1e-12                     # the x-z plane
        assert np.linalg.norm(p - centre) == pytest.approx(0.5, abs=1e-12)
    end = ref(s.duration_s)[0]
    np.testing.assert_allclose(end[:3], START[:3], atol=1e-12)
    assert end[3] - START[3] == pytest.approx(math.pi / 2)


# -- the file format ---------------------------------------------------------------------
def test_every_builtin_loads_and_is_listed(capsys):
    from quadarm_sitl.cli import main
    assert {"hover", "vertical_circle", "figure_eight", "reach_and_hold", "paper_helix",
            "short_hop"} <= set(BUILTIN_SCENARIOS)
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in BUILTIN_SCENARIOS:
        s = load_scenario(BUILTIN[name])
        assert s.description, name
        assert f"builtin:{name}" in out and s.description in out
    assert main(["scenarios", "hover"]) == 0
    assert capsys.readouterr().out == BUILTIN["hover"].read_text()


@pytest.mark.parametrize("name", ["paper_helix", "vertical_circle", "figure_eight",
                                  "reach_and_hold", "hover"])
def test_the_summary_echoes_the_files_own_keys(name):
    """`config.scenario` has every key of the file with the file's value (and the
    defaults the file leaves out)."""
    echoed = load_run_config(overrides={"scenario": f"builtin:{name}"}).to_dict()["scenario"]
    data = tomllib.loads(BUILTIN[name].read_text())

    def same(file_part, echo_part, where):
        for key, value in file_part.items():
            assert key in echo_part, f"{where}.{key}"
            if isinstance(value, dict):
                same(value, echo_part[key], f"{where}.{key}")
            else:
                np.testing.assert_allclose(np.asarray(echo_part[key], float) if not
                                           isinstance(value, str) else 0,
                                           np.asarray(value, float) if not
                                           isinstance(value, str) else 0)
                if isinstance(value, str):
                    assert echo_part[key] == value, f"{where}.{key}"
    same(data, echoed, "scenario")
    json.dumps(echoed)


def test_a_misspelt_key_is_named_with_the_file(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text(SQUARE.replace("duration_s = 22.0", "duraton_s = 22.0"))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    message = str(err.value)
    assert str(path) in message and "scenario.duraton_s" in message
    assert "scenario.duration_s: missing" in message
    path.write_text(SQUARE.replace('type = "waypoints"', 'type = "waypoints"\nradius = 2.0'))
    with pytest.raises(ConfigError, match=r"typo\.toml: .*unknown field.*scenario\.trajectory"
                                          r"\.radius"):
        load_scenario(path)


@pytest.mark.parametrize("change, pattern", [
    (('type = "waypoints"', 'type = "helix"\nradius_m = 1.0\nturns = 1.0\nmove_duration_s = 3.0'
      '\naxis_world = [0.0, 0.0, 1.0]\nstart_direction_world = [0.0, 1.0, 1.0]'),
     r"start_direction_world: .* must be perpendicular to scenario\.trajectory\.axis_world"),
    (('type = "waypoints"', 'type = "helix"\nradius_m = 1.0\nturns = 1.0\nmove_duration_s = 3.0'
      '\naxis_world = [0.0, 0.0, 0.0]'), r"axis_world: must be a non-zero vector"),
    (('type = "waypoints"', 'type = "waypoints"\ntime_law = "min_snap"'),
     r"time_law: 'min_snap' is not one of min_jerk, quintic, linear"),
    (('[5.0, 0.4,', '[5.0, 4000.0,'), r"waypoints\.0: offsets must be within"),
])
def test_bad_scenario_fields_are_named(tmp_path, change, pattern):
    path = tmp_path / "bad.toml"
    text = SQUARE.replace(*change)
    if 'type = "helix"' in text:
        text = text[:text.index("waypoints = [")]
    path.write_text(text)
    with pytest.raises(ConfigError, match=pattern):
        load_scenario(path)


# -- flown --------------------------------------------------------------------------------
def test_the_users_square_flies_on_the_paper_vehicle(square):
    s = run_inproc(load_run_config(overrides={"scenario": str(square)}))
    assert s["stable"] and s["sim_time_s"] == pytest.approx(22.0)
    assert s["ee_pos_err_max_m"] <= 0.08 and s["ee_rot_err_max_rad"] <= 0.07


@pytest.fixture(scope="module")
def circle_runs():
    return {seed: run_inproc(load_run_config(overrides={
        "scenario": "builtin:vertical_circle", "seed": seed})) for seed in range(1, 6)}


@pytest.mark.parametrize("seed", range(1, 6))
def test_vertical_circle_meets_the_helix_bar_on_the_paper_vehicle(circle_runs, seed):
    s = circle_runs[seed]
    assert s["stable"] and s["sim_time_s"] == pytest.approx(25.0)
    assert s["ee_pos_err_max_m"] <= 0.08
    assert -8.0 <= s["rotor_thrust_min_n"] and s["rotor_thrust_max_n"] <= 19.0


@pytest.mark.slow
@pytest.mark.netns
def test_vertical_circle_in_lockstep_equals_in_process(tmp_path):
    from test_wire import assert_lockstep_flies_the_in_process_flight
    assert_lockstep_flies_the_in_process_flight(tmp_path, "--scenario", "builtin:vertical_circle",
                                                "--seed", "2")
