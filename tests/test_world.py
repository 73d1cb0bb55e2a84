"""The world around the plant (docs/scenarios.md, "The world"): the Dryden gusts' statistics,
the drag model, the contact force and its generalized force against Pinocchio's own
external-force dynamics, the payload in the plant's inertia (only after a grasp within
reach of it), the determinism of a gust flight, and every new scenario key's bad-value
error."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy import linalg

from quadarm_sim.aero import Drag
from quadarm_sim.contact import Push, Surface, contact_force
from quadarm_sim.plant import Plant
from quadarm_sim.tomlcheck import ConfigError
from quadarm_sim.vehicle import load_vehicle
from quadarm_sim.wind import (NOISE_INTENSITY, DrydenGusts, Wind, WindChange, WindParams,
                              discrete_gust_filter, mean_wind)
from quadarm_sim.world_spec import GRASP_TOLERANCE_M, Payload, WorldSpec

from quadarm_sitl.config import load_run_config, load_scenario
from quadarm_sitl.config.files import BUILTIN, BUILTIN_SCENARIOS
from quadarm_sitl.flight.inproc import run_inproc
from quadarm_sitl.flight.summary import format_summary

Q0 = [-math.pi / 2, -math.pi / 2, math.pi / 2, 0.0, 0.0]


# -- wind ----------------------------------------------------------------------------------
def test_the_discrete_gust_filters_have_the_intensities_asked_for():
    """The stationary variance of each discretised filter, driven as Wind drives it (white
    noise of intensity pi held over the step), from the discrete Lyapunov equation: sigma^2
    to the discretisation's order (L / V of 15 s against a 4 ms step)."""
    g = DrydenGusts(intensity_m_s=(1.52, 1.52, 0.77), length_scale_m=(15.0, 7.5, 1.0),
                    speed_m_s=3.0)
    dt = 0.004
    A, B, C, D = discrete_gust_filter(g, dt)
    q = NOISE_INTENSITY / dt
    P = linalg.solve_discrete_lyapunov(A, q * B @ B.T)
    variance = np.diag(C @ P @ C.T + q * D @ D.T)
    np.testing.assert_allclose(np.sqrt(variance), g.intensity_m_s, rtol=0.02)


def test_sampled_gusts_have_the_intensities_and_no_mean():
    """Over 1000 s at 250 Hz (length scales of 1 m at 1 m/s: ~1000 correlation times),
    each component's sample standard deviation is its sigma to 6 % (the estimate's own
    spread is about 2 %), its mean near zero."""
    g = DrydenGusts(intensity_m_s=(1.5, 1.0, 0.5), length_scale_m=(1.0, 1.0, 1.0),
                    speed_m_s=1.0)
    wind = Wind(WindParams(gusts=g), 0.004, np.random.default_rng(7))
    samples = np.array([wind.step(k * 0.004) for k in range(250_000)])
    np.testing.assert_allclose(samples.std(axis=0), g.intensity_m_s, rtol=0.06)
    assert np.all(np.abs(samples.mean(axis=0)) < 0.1 * np.array(g.intensity_m_s))


def test_the_mean_wind_steps_and_ramps_at_their_times():
    p = WindParams(mean_world_m_s=(1.0, 0.0, 0.0),
                   changes=(WindChange(2.0, (3.0, 0.0, 0.0), ramp_s=2.0),
                            WindChange(5.0, (0.0, -1.0, 0.0))))
    np.testing.assert_allclose(mean_wind(p, 1.9), [1, 0, 0])
    np.testing.assert_allclose(mean_wind(p, 3.0), [2, 0, 0])
    np.testing.assert_allclose(mean_wind(p, 4.5), [3, 0, 0])
    np.testing.assert_allclose(mean_wind(p, 5.0), [0, -1, 0])


def test_the_gusts_are_carried_at_the_fastest_mean_wind_by_default():
    assert load_scenario(BUILTIN["helix_in_wind"]).world.wind.gusts.speed_m_s == 3.0
    assert load_scenario(BUILTIN["hover_in_gusts"]).world.wind.gusts.speed_m_s == 1.0


def test_the_gust_axes_follow_the_mean_wind():
    u_v_w = Wind.gust_axes(np.array([0.0, 2.0, 0.0]))
    np.testing.assert_allclose(u_v_w, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


# -- drag ----------------------------------------------------------------------------------
def test_the_drag_depends_on_the_velocity_relative_to_the_air():
    """Flying at v in still air and hovering in a wind of -v feel the same drag; the body
    drag is -c v |v|; a rotor's drag and rolling moment act across its axis only."""
    vehicle = load_vehicle(BUILTIN["pelican"])
    drag = Drag(vehicle)
    R = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    f = np.full(4, 3.0)
    v_world = np.array([2.0, -1.0, 0.5])
    moving = drag.body_wrench(R, R.T @ v_world, np.zeros(3), np.zeros(3), f)
    in_wind = drag.body_wrench(R, np.zeros(3), np.zeros(3), -v_world, f)
    np.testing.assert_allclose(moving, in_wind, atol=1e-15)
    # along the rotor axis only body drag acts, with no moment
    up = drag.body_wrench(np.eye(3), np.array([0.0, 0.0, 2.0]), np.zeros(3), np.zeros(3), f)
    c = vehicle.aero.body_drag_n_s2_m2
    np.testing.assert_allclose(up, [0, 0, -c[2] * 4.0, 0, 0, 0], atol=1e-15)
    # across it: body drag plus four rotors' -omega k v, and the rolling moments
    side = drag.body_wrench(np.eye(3), np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), f)
    omega = math.sqrt(3.0 / vehicle.rotors.thrust_coeff_n_s2)
    a = vehicle.aero
    assert side[0] == pytest.approx(-c[0] - 4 * omega * a.rotor_drag_n_s_m, rel=1e-12)
    # the hubs above the CoM: sum of r_i x F_i about y; the rolling moment -omega k_roll v
    expected_my = -4 * omega * a.rotor_drag_n_s_m * a.rotor_height_m
    assert side[4] == pytest.approx(expected_my, rel=1e-12)
    assert side[3] == pytest.approx(-4 * omega * a.rolling_moment_n_s, rel=1e-12)


def test_reading_the_world_state_draws_nothing_from_the_gusts_stream():
    """Only `begin_world_step` (the flight loop's, once a tick) draws the gusts; reading
    `world_state` leaves their random stream where it is and gives the begun step's state,
    and a read of a step not begun is an error, not a draw."""
    gusts = DrydenGusts(intensity_m_s=(1.5, 1.0, 0.5), length_scale_m=(15.0, 7.5, 1.0),
                        speed_m_s=3.0)
    plant = _plant_in(WorldSpec(wind=WindParams((1.0, 0.0, 0.0), (), gusts, True)))
    stream = plant.world.wind.rng.bit_generator
    plant.begin_world_step()
    drawn = stream.state
    first = plant.world_state()
    assert plant.world_state() is first and stream.state == drawn
    plant.step(np.full(4, 5.15), np.zeros(5), 0.004)
    with pytest.raises(RuntimeError, match="before begin_world_step"):
        plant.world_state()
    assert stream.state == drawn
    plant.begin_world_step()
    assert stream.state != drawn and plant.world_state().t_s == pytest.approx(0.004)


# -- contact and pushes --------------------------------------------------------------------
WALL = Surface(point_world_m=(0.2, 0.0, 0.0), normal_world=(-1.0, 0.0, 0.0),
               stiffness_n_m=1000.0, damping_n_s_m=20.0, friction=0.3)


def test_the_contact_force_is_the_spring_damper_and_friction():
    assert not contact_force(WALL, np.array([0.19, 0, 0]), np.array([1.0, 0, 0])).any()
    f = contact_force(WALL, np.array([0.205, 0, 0]), np.array([0.1, 0.0, 0.0]))
    f_n = 1000.0 * 0.005 + 20.0 * 0.1
    np.testing.assert_allclose(f, [-f_n, 0, 0])
    f = contact_force(WALL, np.array([0.205, 0, 0]), np.array([0.0, 0.0, 1.0]))
    assert f[0] == pytest.approx(-5.0)
    assert f[2] == pytest.approx(-0.3 * 5.0 / math.sqrt(1 + 0.01 ** 2))
    # pulling out faster than the spring pushes: no pull
    assert not contact_force(WALL, np.array([0.201, 0, 0]), np.array([-1.0, 0, 0])).any()


def _plant_in(world: WorldSpec, q_joint=Q0) -> Plant:
    plant = Plant(load_vehicle(), 250.0, world=world, seed=1)
    plant.reset([0.0, 0.0, 0.0], [0.1, 0.05, -0.02], q_joint)
    plant.v = np.random.default_rng(3).normal(size=plant.model.nv) * 0.1
    return plant


def test_the_worlds_generalized_force_is_pinocchios_external_force():
    """The contact force through J_e^T and an EE push through the whole Jacobian equal what
    Pinocchio's RNEA gives for the same force applied to the EE's joint (fext, in that
    joint's frame): tau(q, v, a) - tau(q, v, a, fext)."""
    surface = Surface((0.07, 0.0, 0.0), (-1.0, 0.0, 0.0), 1000.0, 20.0, 0.3)
    push = Push(0.0, 1.0, "ee", (0.3, -0.2, 0.5), (0.01, 0.02, -0.03))
    plant = _plant_in(WorldSpec(surface=surface, pushes=(push,)))
    world = plant.world
    plant.begin_world_step()
    tau = world.generalized_force(plant.q, plant.v)
    model = plant.model
    data = model.createData()
    pin.forwardKinematics(model, data, plant.q, plant.v)
    pin.updateFramePlacements(model, data)
    frame = model.frames[plant.ee_frame_id]
    oMf = data.oMf[plant.ee_frame_id]
    v_ee = pin.getFrameVelocity(model, data, plant.ee_frame_id, pin.LOCAL_WORLD_ALIGNED).linear
    f_world = contact_force(surface, oMf.translation, v_ee)
    assert np.linalg.norm(f_world) > 1.0                      # in contact
    wrench = pin.Force(f_world + np.array(push.force_world_n), np.array(push.torque_world_nm))
    at_ee = pin.SE3(np.eye(3), oMf.translation)              # world-aligned, at the EE point
    joint = frame.parentJoint
    fext = [pin.Force.Zero() for _ in range(model.njoints)]
    fext[joint] = data.oMi[joint].actInv(at_ee.act(wrench))
    a = np.zeros(model.nv)
    expected = (pin.rnea(model, data, plant.q, plant.v, a)
                - pin.rnea(model, data, plant.q, plant.v, a, fext))
    np.testing.assert_allclose(tau, expected, atol=1e-10)


def test_a_push_on_the_vehicle_is_its_wrench_in_the_body_frame():
    push = Push(0.0, 1.0, "vehicle", (1.0, 2.0, -0.5), (0.1, 0.0, 0.2))
    plant = _plant_in(WorldSpec(pushes=(push,)))
    plant.begin_world_step()
    tau = plant.world.generalized_force(plant.q, plant.v)
    R = pin.Quaternion(plant.q[3:7]).toRotationMatrix()
    np.testing.assert_allclose(tau[:3], R.T @ push.force_world_n, atol=1e-14)
    np.testing.assert_allclose(tau[3:6], R.T @ push.torque_world_nm, atol=1e-14)
    assert not tau[6:].any()


# -- payload -------------------------------------------------------------------------------
def _ee_start(q_joint=Q0) -> np.ndarray:
    return _plant_in(WorldSpec(), q_joint).truth().ee_p_world_m


def test_the_payload_is_in_the_plants_inertia_while_held():
    payload = Payload(mass_kg=0.2, position_world_m=tuple(_ee_start()), grasp_s=0.008,
                      release_s=0.02, com_ee_m=(0.0, 0.0, 0.01))
    plant = _plant_in(WorldSpec(payload=payload))
    bare = pin.computeTotalMass(plant.model)
    masses = []
    for _ in range(8):
        plant.begin_world_step()
        state = plant.world_state()
        masses.append((state.t_s, pin.computeTotalMass(plant.model), state.payload_mass_kg))
        plant.step(np.full(4, 5.15), np.zeros(5), 0.004)
    for t, total, held in masses:
        inside = 0.008 - 1e-9 <= t < 0.02 - 1e-9
        assert total == pytest.approx(bare + (0.2 if inside else 0.0), abs=1e-12)
        assert held == (0.2 if inside else 0.0)
    # the held payload's CoM is at the EE's point plus its offset
    plant.world.begin_step(0.01, plant.q, plant.v, np.zeros(4))
    data = plant.model.createData()
    com = pin.centerOfMass(plant.model, data, plant.q)
    bare_model = Plant(load_vehicle(), 250.0).model
    com_bare = pin.centerOfMass(bare_model, bare_model.createData(), plant.q)
    pin.forwardKinematics(plant.model, data, plant.q)
    oMf = pin.updateFramePlacement(plant.model, data, plant.ee_frame_id)
    p_payload = oMf.act(np.array([0.0, 0.0, 0.01]))
    np.testing.assert_allclose(com * (bare + 0.2), com_bare * bare + 0.2 * p_payload, atol=1e-12)


def _grasp_over_steps(payload: Payload, steps: int = 6):
    """The world's state and the plant's total mass at each of `steps` plant steps, and the
    EE point at each step's start."""
    plant = _plant_in(WorldSpec(payload=payload))
    out = []
    for _ in range(steps):
        ee = plant.truth().ee_p_world_m
        plant.begin_world_step()
        state = plant.world_state()
        out.append((state, pin.computeTotalMass(plant.model), ee))
        plant.step(np.full(4, 5.15), np.zeros(5), 0.004)
    return out


@pytest.mark.parametrize("offset_m, tolerance_m, grasped", [
    ((0.0, 0.0, 0.02), GRASP_TOLERANCE_M, True),     # in reach
    ((0.5, 0.0, 0.0), GRASP_TOLERANCE_M, False),     # half a metre away: missed
    ((0.0, 0.05, 0.0), GRASP_TOLERANCE_M, False),    # 5 cm: out of the default's reach
    ((0.0, 0.05, 0.0), 0.1, True),                   # ... in a wider gripper's
])
def test_a_grasp_takes_only_with_the_ee_within_the_tolerance_of_the_payload(
        offset_m, tolerance_m, grasped):
    """The grasp is tried once, at the first plant step from grasp_s, against the EE point
    then: in reach the payload's mass is on the plant from then on, out of reach never; the
    state says which, with the distance, from the attempt on."""
    place = _ee_start() + np.asarray(offset_m)
    bare = pin.computeTotalMass(Plant(load_vehicle(), 250.0).model)
    payload = Payload(mass_kg=0.2, position_world_m=tuple(place), grasp_s=0.008,
                      grasp_tolerance_m=tolerance_m)
    for state, total, ee in _grasp_over_steps(payload):
        if state.t_s < 0.008 - 1e-9:
            assert state.payload_grasp == "pending" and state.payload_grasp_distance_m == 0.0
            attempt_ee = None
        else:
            attempt_ee = ee if attempt_ee is None else attempt_ee
            assert state.payload_grasp == ("grasped" if grasped else "missed")
            assert state.payload_grasp_distance_m == pytest.approx(
                float(np.linalg.norm(attempt_ee - place)), abs=1e-12)
        held = grasped and state.t_s >= 0.008 - 1e-9
        assert state.payload_held == held
        assert state.payload_mass_kg == (0.2 if held else 0.0)
        assert total == pytest.approx(bare + (0.2 if held else 0.0), abs=1e-12)


def test_a_world_without_a_payload_says_so():
    plant = _plant_in(WorldSpec(wind=WindParams((1.0, 0.0, 0.0), (), None, True)))
    plant.begin_world_step()
    state = plant.world_state()
    assert state.payload_grasp == "none" and not state.payload_held


# -- determinism and the flights' summaries -----------------------------------------------
def _short(tmp_path, name: str, duration_s: float) -> str:
    text = BUILTIN[name].read_text().replace(
        f"duration_s = {load_scenario(BUILTIN[name]).duration_s}", f"duration_s = {duration_s}")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return str(path)


def test_a_gust_flight_is_the_same_for_its_seed_and_another_for_another(tmp_path):
    scenario = _short(tmp_path, "hover_in_gusts", 3.0)
    runs = {}
    for label, seed in (("a", 5), ("b", 5), ("c", 6)):
        cfg = load_run_config(overrides={"scenario": scenario, "seed": seed})
        runs[label] = run_inproc(cfg, trace_path=tmp_path / f"{label}.npz")
    trace = {k: np.load(tmp_path / f"{k}.npz")["vehicle"] for k in runs}
    assert np.array_equal(trace["a"], trace["b"])
    assert runs["a"]["world"] == runs["b"]["world"]
    assert not np.array_equal(trace["a"], trace["c"])
    assert runs["a"]["world"]["wind_speed_max_m_s"] != runs["c"]["world"]["wind_speed_max_m_s"]


def test_a_flight_that_ends_before_the_grasp_time_never_tries_it(tmp_path):
    """The summary says so (no distance), echoes the place and the default tolerance, and
    the printed lines say the grasp was not tried."""
    path = tmp_path / "late.toml"
    path.write_text(BUILTIN["hover"].read_text().replace("duration_s = 20.0", "duration_s = 1.0")
                    + '[payload]\nmass_kg = 0.01\nposition_world_m = "ee_reference_at_grasp"\n'
                      "grasp_s = 1.0\n")
    summary = run_inproc(load_run_config(overrides={"scenario": str(path), "seed": 1}))
    assert summary["world"]["payload_grasp"] == "pending"
    assert summary["world"]["payload_grasp_distance_m"] is None
    assert summary["world"]["payload_held_s"] == 0.0
    payload = summary["config"]["scenario"]["payload"]
    assert payload["position_world_m"] == "ee_reference_at_grasp"
    assert payload["grasp_tolerance_m"] == GRASP_TOLERANCE_M
    assert "payload grasp        not tried at 1.00 s: the flight ended before" in \
        format_summary(summary)


def test_a_still_air_summary_has_no_world():
    cfg = load_run_config(overrides={"scenario": str(BUILTIN["short_hop"]), "seed": 1})
    assert run_inproc(cfg)["world"] is None


# -- the scenario keys: each bad value named -------------------------------------------------
BASE = BUILTIN["hover"].read_text().replace("duration_s = 20.0", "duration_s = 10.0")
PAYLOAD = "[payload]\nmass_kg = 0.2\nposition_world_m = [0.0, 0.0, -0.32]\n"


@pytest.mark.parametrize("tables, pattern", [
    ("[wind]\nmean_world_m_s = [60.0, 0.0, 0.0]", r"wind\.mean_world_m_s\[0\]: 60\.0"),
    ("[wind]\nmean_world_m_s = [40.0, 40.0, 0.0]", r"wind\.mean_world_m_s: .* faster than 50"),
    ("[wind]\nmean_world_m_s = [1.0, 0.0]", r"wind\.mean_world_m_s: must be a list of 3"),
    ("[wind]\ndrag = 1", r"wind\.drag: must be true or false"),
    ("[wind]\nspeed = 3.0", r"wind: unknown field\(s\) scenario\.wind\.speed"),
    ("[wind.gusts]\nintensity_m_s = [-1.0, 0.0, 0.0]\nlength_scale_m = [1.0, 1.0, 1.0]",
     r"wind\.gusts\.intensity_m_s\[0\]: -1\.0"),
    ("[wind.gusts]\nintensity_m_s = [1.0, 1.0, 1.0]\nlength_scale_m = [0.0, 1.0, 1.0]",
     r"wind\.gusts\.length_scale_m\[0\]: 0\.0"),
    ("[wind.gusts]\nintensity_m_s = [1.0, 1.0, 1.0]", r"wind\.gusts\.length_scale_m: missing"),
    ("[wind.gusts]\nintensity_m_s = [1.0, 1.0, 1.0]\nlength_scale_m = [1.0, 1.0, 1.0]\n"
     "speed_m_s = 0.0", r"wind\.gusts\.speed_m_s: 0\.0 out of range"),
    ("[[wind.changes]]\nat_s = 12.0\nto_world_m_s = [1.0, 0.0, 0.0]",
     r"wind\.changes\.0\.at_s: 12\.0 out of range"),
    ("[[wind.changes]]\nat_s = 2.0\nto_world_m_s = [1.0, 0.0, 0.0]\n"
     "[[wind.changes]]\nat_s = 1.0\nto_world_m_s = [0.0, 0.0, 0.0]",
     r"wind\.changes\.1\.at_s: 1 is not after"),
    ("[[wind.changes]]\nat_s = 2.0\nto_world_m_s = [1.0, 0.0, 0.0]\nramp_s = -1.0",
     r"wind\.changes\.0\.ramp_s: -1\.0 out of range"),
    ("[wind]\nchanges = 3", r"wind\.changes: must be an array of tables"),
    ("[[wind.changes]]\nat_s = 2.0\nto_world_m_s = [1.0, \"x\", 0.0]",
     r"wind\.changes\.0\.to_world_m_s\[1\]"),
    ("[payload]\nmass_kg = 0.0", r"payload\.mass_kg: 0\.0 out of range"),
    (PAYLOAD + "grasp_s = 5.0\nrelease_s = 4.0",
     r"payload\.release_s: 4 must be after scenario\.payload\.grasp_s"),
    (PAYLOAD + "grasp_s = 11.0", r"payload\.grasp_s: 11\.0 out of range"),
    (PAYLOAD + "inertia_diag_kg_m2 = [-1.0, 0.0, 0.0]",
     r"payload\.inertia_diag_kg_m2\[0\]"),
    (PAYLOAD + "com_ee_m = [2.0, 0.0, 0.0]", r"payload\.com_ee_m\[0\]: 2\.0"),
    (PAYLOAD + "told = \"yes\"", r"payload\.told: must be true or false"),
    ("[payload]\nmass_kg = 0.2\ngrasp_s = 4.0", r"payload\.position_world_m: missing \(required\)"),
    ("[payload]\nmass_kg = 0.2\nposition_world_m = \"here\"",
     r"payload\.position_world_m: must be 3 numbers \(m, world z-up\) or \"ee_reference_at_grasp\""),
    ("[payload]\nmass_kg = 0.2\nposition_world_m = [1.0, 2.0]",
     r"payload\.position_world_m: must be 3 numbers"),
    ("[payload]\nmass_kg = 0.2\nposition_world_m = [0.0, 2e4, 0.0]",
     r"payload\.position_world_m\[1\]: 20000\.0"),
    (PAYLOAD + "grasp_tolerance_m = 0.0", r"payload\.grasp_tolerance_m: 0\.0 out of range"),
    (PAYLOAD + "grasp_tolerance_m = 2.0", r"payload\.grasp_tolerance_m: 2\.0 out of range"),
    ("[surface]\npoint_world_m = [0.2, 0.0, 0.0]\nnormal_world = [0.0, 0.0, 0.0]\n"
     "stiffness_n_m = 100.0", r"surface\.normal_world: must be a non-zero vector"),
    ("[surface]\npoint_world_m = [0.2, 0.0, 0.0]\nnormal_world = [1.0, 0.0, 0.0]\n"
     "stiffness_n_m = 0.0", r"surface\.stiffness_n_m: 0\.0 out of range"),
    ("[surface]\npoint_world_m = [0.2, 0.0, 0.0]\nnormal_world = [1.0, 0.0, 0.0]\n"
     "stiffness_n_m = 100.0\ndamping_n_s_m = -1.0", r"surface\.damping_n_s_m: -1\.0"),
    ("[surface]\npoint_world_m = [0.2, 0.0, 0.0]\nnormal_world = [1.0, 0.0, 0.0]\n"
     "stiffness_n_m = 100.0\nfriction = 3.0", r"surface\.friction: 3\.0 out of range"),
    ("[surface]\nnormal_world = [1.0, 0.0, 0.0]\nstiffness_n_m = 100.0",
     r"surface\.point_world_m: missing"),
    ("[[pushes]]\nat_s = -1.0\nduration_s = 0.1\non = \"vehicle\"\nforce_world_n = [1.0, 0.0, 0.0]",
     r"pushes\.0\.at_s: -1\.0 out of range"),
    ("[[pushes]]\nat_s = 1.0\nduration_s = 0.0\non = \"vehicle\"\nforce_world_n = [1.0, 0.0, 0.0]",
     r"pushes\.0\.duration_s: 0\.0 out of range"),
    ("[[pushes]]\nat_s = 1.0\nduration_s = 0.1\non = \"arm\"\nforce_world_n = [1.0, 0.0, 0.0]",
     r"pushes\.0\.on: 'arm' is not one of vehicle, ee"),
    ("[[pushes]]\nat_s = 1.0\nduration_s = 0.1\non = \"ee\"\nforce_world_n = [2000.0, 0.0, 0.0]",
     r"pushes\.0\.force_world_n\[0\]: 2000\.0"),
    ("[[pushes]]\nat_s = 1.0\nduration_s = 0.1\non = \"ee\"\nforce_world_n = [1.0, 0.0, 0.0]\n"
     "torque_world_nm = [500.0, 0.0, 0.0]", r"pushes\.0\.torque_world_nm\[0\]: 500\.0"),
    ("[[pushes]]\nat_s = 1.0\nduration_s = 0.1\non = \"ee\"\nforce_world_n = [1.0, 0.0, 0.0]\n"
     "forse = 1", r"pushes\.0: unknown field\(s\) scenario\.pushes\.0\.forse"),
])
def test_each_world_key_has_its_bad_value_error(tmp_path, tables, pattern):
    path = tmp_path / "bad.toml"
    path.write_text(BASE + tables + "\n")
    with pytest.raises(ConfigError, match=pattern) as err:
        load_scenario(path)
    assert "\n" not in str(err.value) and "bad.toml" in str(err.value)


@pytest.mark.parametrize("aero, pattern", [
    ("body_drag_n_s2_m2 = [-0.01, 0.01, 0.02]", r"vehicle\.aero\.body_drag_n_s2_m2\[0\]"),
    ("rotor_drag_n_s_m = 2.0", r"vehicle\.aero\.rotor_drag_n_s_m: 2\.0 out of range"),
    ("rolling_moment_n_s = -1e-6", r"vehicle\.aero\.rolling_moment_n_s: -1e-06 out of range"),
    ("rotor_height_m = 9.0", r"vehicle\.aero\.rotor_height_m: 9\.0 out of range"),
    ("rotor_drag = 1e-4", r"vehicle\.aero: unknown field\(s\) vehicle\.aero\.rotor_drag"),
])
def test_each_aero_key_has_its_bad_value_error(tmp_path, aero, pattern):
    text = BUILTIN["pelican"].read_text()
    start = text.index("[aero]")
    end = text.index("[gravity]")
    path = tmp_path / "v.toml"
    path.write_text(text[:start] + "[aero]\n" + aero + "\n\n" + text[end:])
    with pytest.raises(ConfigError, match=pattern) as err:
        load_vehicle(path)
    assert "\n" not in str(err.value)


# -- the world's keys, read and written -------------------------------------------------
# A world giving every key of every table, none at its default.
EVERY_WORLD_KEY = {
    "wind": {"mean_world_m_s": [1.0, 0.5, 0.0],
             "changes": [{"at_s": 1.0, "to_world_m_s": [2.0, 0.0, 0.0], "ramp_s": 0.5}],
             "gusts": {"intensity_m_s": [0.5, 0.5, 0.25], "length_scale_m": [15.0, 7.5, 1.0],
                       "speed_m_s": 2.5},
             "drag": False},
    "payload": {"mass_kg": 0.1, "position_world_m": [0.0, 0.1, -0.6], "grasp_s": 1.0,
                "release_s": 3.0, "grasp_tolerance_m": 0.05,
                "inertia_diag_kg_m2": [1e-4, 2e-4, 3e-4], "com_ee_m": [0.0, 0.0, 0.02],
                "told": True},
    "surface": {"point_world_m": [1.0, 0.0, 0.0], "normal_world": [-1.0, 0.0, 0.0],
                "stiffness_n_m": 100.0, "damping_n_s_m": 1.0, "friction": 0.2},
    "pushes": [{"at_s": 1.0, "duration_s": 0.5, "on": "ee", "force_world_n": [1.0, 0.0, 0.0],
                "torque_world_nm": [0.0, 0.0, 0.1]}],
}


def _world_read(tables: dict, duration_s: float) -> WorldSpec:
    from quadarm_sim.tomlcheck import Table
    from quadarm_sitl.config.world import world_from
    return world_from(Table(tables, "scenario"), duration_s)


def _as_file(written):
    """What world_to_dict wrote, as a file gives it: a null key absent."""
    if isinstance(written, dict):
        return {k: _as_file(v) for k, v in written.items() if v is not None}
    if isinstance(written, list):
        return [_as_file(v) for v in written]
    return written


def test_a_world_of_every_key_is_written_back_key_for_key():
    """Read then written: the same tables, so no key is read that is not written (nor
    written that is not read: the reader refuses a key it does not know)."""
    from quadarm_sitl.config.world import world_to_dict
    written = world_to_dict(_world_read(EVERY_WORLD_KEY, 10.0))
    assert written == EVERY_WORLD_KEY


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_each_builtin_scenarios_world_reads_back_as_written(name):
    from quadarm_sitl.config.world import world_to_dict
    scenario = load_scenario(BUILTIN[name])
    again = _world_read(_as_file(world_to_dict(scenario.world)), scenario.duration_s)
    assert again == scenario.world
