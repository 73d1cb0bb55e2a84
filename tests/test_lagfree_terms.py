"""Numerical checks of the terms of the `lagfree` profile (docs/gains.md), each against an
independent computation: finite differences of the function it differentiates, Pinocchio's
own kinematics, the closed form of the alpha-beta filter, and a flight for the adaptation.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from quadarm_iface.frames import euler_rate_map, euler_rate_map_dot
from quadarm_sim.description import EE_FRAME, build_xi_model
from quadarm_sitl.config import load_run_config
from quadarm_sitl.controller.clik import Clik
from quadarm_sitl.controller.dynamics import NominalModel, xi_from
from quadarm_sitl.controller.flatness import tilt_reference_rates
from quadarm_sitl.controller.pose_observer import (PoseObserver, start_gains,
                                                   steady_state_gain)
from quadarm_sitl.controller.position import thrust_and_tilt
from quadarm_sitl.flight.controllers import build_controller
from quadarm_sitl.flight.inputs import flight_start
from quadarm_sitl.flight.loop import InProcessLink, TickLoop


@pytest.fixture(scope="module")
def cfg():
    return load_run_config()


def _central(f, t, h):
    return (f(t + h) - f(t - h)) / (2 * h), (f(t + h) - 2 * f(t) + f(t - h)) / h ** 2


def test_tilt_reference_rates_are_the_derivatives_of_eqs_25_27():
    """(25), (27) along a smooth u_f(t), psi(t): the chain rule against finite differences."""
    def u(t):
        return np.array([3 * math.sin(1.3 * t) + 1, -2 * math.cos(0.7 * t),
                         20 + 5 * math.sin(2 * t)])

    def psi(t):
        return 0.4 * math.sin(0.9 * t) + 0.2

    def tilt(t):
        _f, theta, phi = thrust_and_tilt(u(t), psi(t))
        return np.array([theta, phi])

    h = 1e-4
    for t in (0.3, 1.1, 2.7, 4.0):
        du, ddu = _central(u, t, h)
        dpsi, ddpsi = _central(psi, t, h)
        r = tilt_reference_rates(u(t), du, ddu, psi(t), dpsi, ddpsi)
        d1, d2 = _central(tilt, t, h)
        np.testing.assert_allclose([r.theta_dot, r.phi_dot], d1, rtol=0, atol=1e-7)
        np.testing.assert_allclose([r.theta_ddot, r.phi_ddot], d2, rtol=0, atol=1e-5)


def test_euler_rate_map_dot_is_the_derivative_of_T():
    def angles(t):
        return np.array([0.7 * math.sin(t), 0.4 * math.cos(1.3 * t), -0.5 * t])

    for t in (0.2, 1.4):
        rate, _ = _central(angles, t, 1e-6)
        fd = (euler_rate_map(angles(t + 1e-6)) - euler_rate_map(angles(t - 1e-6))) / 2e-6
        np.testing.assert_allclose(euler_rate_map_dot(angles(t), rate), fd, atol=1e-8)


def _clik_case(cfg):
    model = NominalModel(cfg.vehicle)
    clik = Clik(model, 50.0, 0.004)

    def x_d(t):
        return np.array([0.3 * math.sin(t), 0.2 * math.cos(0.7 * t), -0.4 + 0.1 * t,
                         0.2 * math.sin(0.5 * t), 0.1 * t, 0.05 * math.cos(t)])

    def sigma(t):
        return np.array([0.05 * math.sin(1.3 * t), -0.04 * math.cos(0.9 * t)])

    q0 = np.asarray(cfg.scenario.initial.q_joint_rad)
    clik.reset(np.concatenate([[0.0, 0.0, 0.0, 0.1], q0]), x_d(0.0), sigma(0.0))
    return clik, x_d, sigma


@pytest.mark.parametrize("rate_term", [False, True])
def test_eq16_prime_is_the_time_derivative_of_the_clik(cfg, rate_term):
    """zeta_r_ddot of (16') against the central difference of (16)'s zeta_r_dot along the
    CLIK's own motion (zeta_r moving at zeta_r_dot, x_e,d and sigma_b at their rates), at
    a vanishing step (dt -> 0: the Euler step's own term of (16') then vanishes)."""
    clik, x_d, sigma = _clik_case(cfg)
    clik.dt = 1e-9
    h = 1e-5
    for t in (0.0, 0.7, 1.9):
        clik.reset(clik.zeta_r, x_d(t), sigma(t))
        v_d, a_d = _central(x_d, t, 1e-4)
        s_dot, s_ddot = _central(sigma, t, 1e-4)
        rate = s_dot if rate_term else None

        def zeta_dot(z, tt):
            clik.zeta_r = z.copy()
            vd, _ = _central(x_d, tt, 1e-4)
            sd, _ = _central(sigma, tt, 1e-4)
            return clik.step(x_d(tt), vd, sigma(tt), sd if rate_term else None)[1]

        z = clik.zeta_r.copy()
        _zr, zd, zdd = clik.step(x_d(t), v_d, sigma(t), rate, x_d_ddot=a_d,
                                 sigma_b_motion=s_dot, sigma_b_accel=s_ddot)
        fd = (zeta_dot(z + h * zd, t + h) - zeta_dot(z - h * zd, t - h)) / (2 * h)
        scale = max(1.0, float(np.abs(fd).max()))
        np.testing.assert_allclose(zdd, fd, rtol=0, atol=2e-5 * scale)
        clik.zeta_r = z


def test_the_jacobian_rate_of_eq16_prime_gives_pinocchios_classical_acceleration(cfg):
    """J_dot xi_dot (the central difference along the motion that (16') uses) against
    Pinocchio's classical acceleration of the EE at zero joint acceleration; and the
    reason (16') does not use getFrameJacobianTimeVariation: for the xi model's composite
    root joint it is not d/dt J."""
    model = build_xi_model(cfg.vehicle)
    data = model.createData()
    frame = model.getFrameId(EE_FRAME)
    nominal = NominalModel(cfg.vehicle)
    rng = np.random.default_rng(3)
    xi, xi_dot = rng.normal(size=11) * 0.4, rng.normal(size=11)
    h = 1e-6
    J_dot = (nominal.ee_jacobian(xi + h * xi_dot) - nominal.ee_jacobian(xi - h * xi_dot)) / (2 * h)
    pin.forwardKinematics(model, data, xi, xi_dot, np.zeros(11))
    pin.updateFramePlacements(model, data)
    classical = pin.getFrameClassicalAcceleration(model, data, frame,
                                                  pin.LOCAL_WORLD_ALIGNED).vector
    np.testing.assert_allclose(J_dot @ xi_dot, classical, rtol=0, atol=1e-7)
    pin.computeJointJacobiansTimeVariation(model, data, xi, xi_dot)
    pinocchio_rate = pin.getFrameJacobianTimeVariation(model, data, frame,
                                                       pin.LOCAL_WORLD_ALIGNED)
    assert np.abs(pinocchio_rate - J_dot).max() > 1e-3


def test_the_clik_acceleration_follows_its_discrete_sequence(cfg):
    """At the run's tick (K dt = 0.2), (16') with the Euler step's own term follows the
    CLIK's own output sequence (its central difference): the vehicle's position within
    2 %; the joints, whose discrete null-space motion has O(K dt) terms of its own that
    (16') does not model, within 10 % of the largest component."""
    clik, x_d, sigma = _clik_case(cfg)
    dt = clik.dt
    outs = []
    for k in range(400):
        t = k * dt
        v_d, a_d = _central(x_d, t, 1e-4)
        s_dot, _ = _central(sigma, t, 1e-4)
        _zr, zd, zdd = clik.step(x_d(t), v_d, sigma(t), None, x_d_ddot=a_d,
                                 sigma_b_motion=s_dot)
        outs.append((zd, zdd))
    for k in range(100, 399, 50):
        fd = (outs[k + 1][0] - outs[k - 1][0]) / (2 * dt)
        scale = np.abs(fd).max()
        np.testing.assert_allclose(outs[k][1][:3], fd[:3], rtol=0, atol=0.02 * scale + 1e-4)
        np.testing.assert_allclose(outs[k][1], fd, rtol=0, atol=0.10 * scale + 1e-4)


def test_the_arms_tilt_correction_is_the_arms_least_squares_answer_to_the_tilt(cfg):
    """The joints' correction for a tilt d_sigma the CLIK did not take: the first-order EE
    twist it leaves, J_q dq + J_sigma d_sigma (eq. 10's columns), is orthogonal to what the
    arm can move (least squares over the five joints); flown, the vehicle tilted by d_sigma
    with the joints moved moves the EE's pose [position; rotation vector] less than without
    the correction; the vehicle's references stay."""
    controller = build_controller(load_run_config(overrides={"gains": "lagfree"}))
    model = controller.model
    q0 = np.asarray(cfg.scenario.initial.q_joint_rad)
    zeta = np.concatenate([[0.2, -0.1, 1.0, 0.3], q0 + 0.1])
    sigma = np.array([0.05, -0.03])
    J = model.ee_jacobian(xi_from(zeta, sigma))
    controller.clik.jacobian = J
    d_sigma = np.array([0.02, -0.015])
    moved, _rate = controller._arm_tilt_correction(zeta, np.zeros(9), d_sigma, np.zeros(2))
    assert np.array_equal(moved[:4], zeta[:4])
    residual = J[:, 6:] @ (moved[4:] - zeta[4:]) + J[:, 4:6] @ d_sigma
    np.testing.assert_allclose(J[:, 6:].T @ residual, 0.0, atol=1e-12)

    def pose_change(z):
        p0, R0, _ = model.ee_pose_jacobian(xi_from(zeta, sigma))
        p, R, _ = model.ee_pose_jacobian(xi_from(z, sigma + d_sigma))
        return np.concatenate([p - p0, pin.log3(R @ R0.T)])

    assert np.linalg.norm(pose_change(moved)) < 0.5 * np.linalg.norm(pose_change(zeta))


def test_the_observers_gain_solves_the_discrete_riccati_equation():
    """K against SciPy's solution of the discrete algebraic Riccati equation of the same
    model (continuous white acceleration noise, and the random walk of b)."""
    from scipy.linalg import solve_discrete_are
    T, sigma_z = 0.04, 5e-3
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0.0, 0.0]])
    for sigma_a, sigma_b in ((0.01, 0.0), (0.3, 0.1), (3.0, 2.0)):
        q_a = sigma_a ** 2 * np.array([[T ** 3 / 3, T ** 2 / 2, 0], [T ** 2 / 2, T, 0], [0, 0, 0]])
        q_b = sigma_b ** 2 * np.array([[T ** 5 / 20, T ** 4 / 8, T ** 3 / 6],
                                       [T ** 4 / 8, T ** 3 / 3, T ** 2 / 2],
                                       [T ** 3 / 6, T ** 2 / 2, T]])
        Q = q_a + q_b + 1e-30 * np.eye(3)
        P = solve_discrete_are(F.T, H.T, Q, np.array([[sigma_z ** 2]]))
        expected = (P @ H.T / (H @ P @ H.T + sigma_z ** 2)).ravel()
        K = steady_state_gain(T, sigma_z, sigma_a, sigma_b)
        np.testing.assert_allclose(K, expected, rtol=1e-5, atol=1e-9)


def test_the_planned_vehicle_paths_jerk_and_snap_are_its_positions_finite_differences():
    """`lagfree`'s tilt flatness takes the vehicle's planned path's jerk and snap
    (planned_path.py: the EE's, plus the filtered rates of the vehicle's acceleration
    less the EE's, the filter's delay taken back by running ahead). Against third and
    fourth finite differences of that path's own positions over the paper's helix (past
    the move's first and last second, where the time law's jerk steps): within 1 % and 5 %
    of their largest values; and the vehicle's jerk is not the EE's (3-4 % apart)."""
    cfg = load_run_config(overrides={"gains": "lagfree"})
    ctrl = build_controller(cfg)
    path = ctrl.vehicle_path
    init = cfg.scenario.initial
    path.start(np.concatenate([init.p_world_m, init.euler_zyx_rad[:1], init.q_joint_rad]), 0.0)
    dt, lead = path.dt, path.lead_ticks
    n = round(cfg.scenario.trajectory.move_duration_s / dt)
    ahead, jerk, snap, ee_jerk = [], [], [], []
    for k in range(n):
        ahead.append(path.clik.zeta_r[:3].copy())          # p_r at t_{k + lead}
        j, s = path.jerk_and_snap(k * dt)
        path.advance(k * dt)
        jerk.append(j)
        snap.append(s)
        ee_jerk.append(ctrl.reference.jerk_and_snap(k * dt)[0][:3])
    p = np.array(ahead)
    fd_jerk = np.gradient(np.gradient(np.gradient(p, dt, axis=0), dt, axis=0), dt, axis=0)
    fd_snap = np.gradient(fd_jerk, dt, axis=0)
    inner = slice(round(1.0 / dt), n - round(1.0 / dt))
    at = slice(inner.start - lead, inner.stop - lead)       # the same times in `ahead`
    jerk, snap, ee_jerk = np.array(jerk)[inner], np.array(snap)[inner], np.array(ee_jerk)[inner]
    assert np.abs(jerk - fd_jerk[at]).max() <= 0.01 * np.abs(jerk).max()
    assert np.abs(snap - fd_snap[at]).max() <= 0.05 * np.abs(snap).max()
    assert np.abs(jerk - ee_jerk).max() >= 0.02 * np.abs(ee_jerk).max()


def test_reading_the_planned_paths_jerk_and_snap_leaves_the_path_where_it_is():
    """`jerk_and_snap` reads; only `advance` (the controller's, once a tick) moves the
    planned path: read twice, the same values and the same planned state; advanced, the
    path moves on."""
    cfg = load_run_config(overrides={"gains": "lagfree"})
    path = build_controller(cfg).vehicle_path
    init = cfg.scenario.initial
    path.start(np.concatenate([init.p_world_m, init.euler_zyx_rad[:1], init.q_joint_rad]), 0.0)
    t = 0.0
    for _ in range(200):                   # under way: the lead taken up, the helix started
        path.advance(t)
        t += path.dt
    zeta_r = path.clik.zeta_r.copy()
    first, again = path.jerk_and_snap(t), path.jerk_and_snap(t)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(path.clik.zeta_r, zeta_r)
    path.advance(t)
    assert np.abs(path.clik.zeta_r - zeta_r).max() > 0
    assert np.abs(path.jerk_and_snap(t + path.dt)[0] - first[0]).max() > 0


def test_the_observer_started_at_rest_averages_its_first_samples():
    """A body at rest, with no process noise: the Kalman filter started from it (x = z_0,
    v = b = 0 known) is the running mean of the samples, so its estimate after k + 1
    samples is their mean; the gains then reach the steady state's."""
    dt, T, sigma_z = 0.004, 0.04, 5e-3
    obs = PoseObserver(dt, T, [sigma_z], [1e-9], [1e-9], [False])
    z = 0.3 + sigma_z * np.random.default_rng(7).standard_normal(40)
    for k in range(40 * 10):
        obs.predict(k * dt, np.zeros(1))
        if k % 10 == 0:
            obs.correct(z[k // 10 : k // 10 + 1], k * dt)
            assert obs.x[0] == pytest.approx(z[: k // 10 + 1].mean(), abs=1e-9)
            assert abs(obs.v[0]) < 1e-9
    gains = start_gains(T, sigma_z, 0.013, 0.23)
    assert gains[0, 0] == pytest.approx(0.5, abs=1e-3)      # z_1 against z_0: half each
    np.testing.assert_allclose(gains[-1], steady_state_gain(T, sigma_z, 0.013, 0.23),
                               rtol=1e-3)


def test_the_observer_predicts_exactly_between_samples_and_takes_a_late_sample_at_its_stamp():
    """With the true acceleration as its input, noise-free 25 Hz samples of a moving
    body leave the observer on the true path at every tick; a sample that arrives late
    is compared with the prediction for its stamp (no jump)."""
    dt, T = 0.004, 0.04
    obs = PoseObserver(dt, T, [5e-3], [0.1], [0.0], [False])

    def x(t):
        return 0.3 * t * t + 0.5 * t       # constant acceleration 0.6

    late = 0.008                            # each sample arrives two ticks after its stamp
    for k in range(201):
        t = k * dt
        obs.predict(t, np.array([0.6]))
        stamp = round((t - late) / T) * T
        if k == 0:
            obs.correct(np.array([x(0.0)]), 0.0)
            obs.v = np.array([0.5])
        elif k % 10 == 2:
            obs.correct(np.array([x(stamp)]), stamp)
        assert obs.x[0] == pytest.approx(x(t), abs=1e-9)
    assert obs.v[0] == pytest.approx(0.6 * 200 * dt + 0.5, abs=1e-9)


def test_the_translational_inertia_scale_adapts_to_the_model_error(tmp_path):
    """Paper conditions without the noise: the nominal M is 0.9 times the true one; flying
    the paper task, `lagfree`'s estimate of the translational inertia's scale moves from 1
    to 1 / 0.9 (within 5 %) by the end of the helix."""
    conditions = tmp_path / "conditions.toml"
    conditions.write_text("[quiet]\ncontrol_rate_hz = 250.0\npose_rate_hz = 25.0\n"
                          "joint_rate_hz = 250.0\nsensor_noise = false\n"
                          "inertia_scale = 0.9\n")
    cfg = load_run_config(overrides={"gains": "lagfree", "conditions": "quiet",
                                     "conditions_file": str(conditions)})
    start = flight_start(cfg)
    controller = build_controller(cfg, reference=start.reference)
    summary = TickLoop(cfg, InProcessLink(controller), start=start).run()
    assert summary["stable"]
    assert controller.translation_scale == pytest.approx(1 / 0.9, rel=0.05)
