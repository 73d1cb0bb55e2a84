"""Numerical checks of the vehicle model, the frames and the controller's model-based pieces.

Everything here is checked against an independent computation written in this file
(standard DH forward kinematics, cross products for the rotor wrench, the velocity
transform between the free-flyer and the xi coordinates, finite differences), never
against the code under test itself. Equation numbers are those of Arleo et al. (MED 2013)
in the checked forms of docs/model-decisions.md.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from quadarm_iface.frames import (euler_rate_map, rotation_from_zyx, wrap_angle,
                                  zyx_from_rotation)
from quadarm_sim.description import (BODY_LINK, EE_FRAME, LINK_NAMES, SHIPPED_URDF,
                                     build_plant_model, build_xi_model, urdf_text)
from quadarm_sim.linalg import SingularMatrixError, solve, solve_spd
from quadarm_sim.plant import Plant
from quadarm_sim.rotors import RotorModel, allocation_matrix
from quadarm_sim.vehicle import N_JOINTS, load_vehicle
from quadarm_sitl.controller.allocation import RotorAllocation
from quadarm_sitl.controller.attitude import body_torque
from quadarm_sitl.controller.clik import Clik, ClikSingularityError
from quadarm_sitl.controller.dynamics import (SIGMA_COLS, ZETA_COLS, NominalModel,
                                              mass_matrix_norms, xi_from)
from quadarm_sitl.controller.position import thrust_and_tilt

N_RANDOM = 8


# --------------------------------------------------------------------------------------
# Independent helpers (plain numpy; nothing from the package under test)

def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def R_zyx(psi, theta, phi):
    """eq. (1)."""
    return rz(psi) @ ry(theta) @ rx(phi)


def T_map(psi, theta):
    """T(phi_b) of eq. (9): omega_world = T phi_b_dot."""
    return np.array([[0.0, -math.sin(psi), math.cos(psi) * math.cos(theta)],
                     [0.0, math.cos(psi), math.sin(psi) * math.cos(theta)],
                     [1.0, 0.0, -math.sin(theta)]])


def homog(R=np.eye(3), p=np.zeros(3)):
    H = np.eye(4)
    H[:3, :3] = R
    H[:3, 3] = p
    return H


def vee(W):
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def dh_chain(params, p_body, R_body, q):
    """World poses (4x4) of DH frames 0..5 by standard DH:
    T_i = Rz(q_i + theta0_i) Tz(d_i) Tx(a_i) Rx(alpha_i), after body pose and arm mount."""
    arm = params.arm
    roll, pitch, yaw = arm.base_rpy_body_rad
    H = homog(R_body, p_body) @ homog(rz(yaw) @ ry(pitch) @ rx(roll), np.array(arm.base_offset_body_m))
    frames = [H]
    for qi, (d, theta0, a, alpha) in zip(q, arm.dh):
        A = (homog(rz(qi + theta0)) @ homog(p=np.array([0.0, 0.0, d]))
             @ homog(p=np.array([a, 0.0, 0.0])) @ homog(rx(alpha)))
        H = H @ A
        frames.append(H)
    return frames


def random_xi(rng, tilt=1.2):
    return np.concatenate([rng.uniform(-2.0, 2.0, 3), [rng.uniform(-math.pi, math.pi)],
                           rng.uniform(-tilt, tilt, 2), rng.uniform(-math.pi, math.pi, N_JOINTS)])


def ff_config(xi):
    """Free-flyer configuration [p, quat_xyzw, q] of the same pose as xi."""
    quat = pin.Quaternion(R_zyx(*xi[3:6]))
    quat.normalize()
    return np.concatenate([xi[:3], quat.coeffs(), xi[6:]])


def S_matrix(xi):
    """v_ff = S(xi) xi_dot: v_body = R^T p_dot, w_body = R^T T phi_b_dot, qd = q_dot."""
    R = R_zyx(*xi[3:6])
    S = np.zeros((11, 11))
    S[0:3, 0:3] = R.T
    S[3:6, 3:6] = R.T @ T_map(xi[3], xi[4])
    S[6:, 6:] = np.eye(N_JOINTS)
    return S


def S_dot(xi, xi_dot, eps=1e-6):
    return (S_matrix(xi + eps * xi_dot) - S_matrix(xi - eps * xi_dot)) / (2 * eps)


def sym(M):
    return np.triu(M) + np.triu(M, 1).T


def perturbed_vehicle(rng):
    """The default vehicle with a random (generic) DH table and arm mount: exercises the
    theta offsets, d, a and alpha of every row, which the paper's table mostly zeroes."""
    base = load_vehicle()
    dh = tuple((float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-math.pi, math.pi)),
                float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-math.pi, math.pi)))
               for _ in range(N_JOINTS))
    arm = dataclasses.replace(
        base.arm, dh=dh,
        base_offset_body_m=tuple(float(v) for v in rng.uniform(-0.2, 0.2, 3)),
        base_rpy_body_rad=tuple(float(v) for v in rng.uniform(-1.4, 1.4, 3)))
    return dataclasses.replace(base, arm=arm)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


@pytest.fixture
def rng():
    return np.random.default_rng(20130625)


def vehicles():
    return [load_vehicle(), perturbed_vehicle(np.random.default_rng(7)),
            perturbed_vehicle(np.random.default_rng(8))]


# --------------------------------------------------------------------------------------
# Description: forward kinematics, URDF, mass distribution

@pytest.mark.parametrize("params", vehicles(), ids=["default", "generic_dh_a", "generic_dh_b"])
def test_forward_kinematics_matches_standard_dh(params, rng):
    ff, xim = build_plant_model(params), build_xi_model(params)
    dff, dxi = ff.createData(), xim.createData()
    ee_ff, ee_xi = ff.getFrameId(EE_FRAME), xim.getFrameId(EE_FRAME)
    for _ in range(N_RANDOM):
        xi = random_xi(rng, tilt=math.pi)
        R_b = R_zyx(*xi[3:6])
        chain = dh_chain(params, xi[:3], R_b, xi[6:])
        expected = chain[-1]
        for model, data, q, fid in ((ff, dff, ff_config(xi), ee_ff), (xim, dxi, xi, ee_xi)):
            pin.framesForwardKinematics(model, data, q)
            got = data.oMf[fid]
            np.testing.assert_allclose(got.rotation, expected[:3, :3], atol=1e-12, rtol=0)
            np.testing.assert_allclose(got.translation, expected[:3, 3], atol=1e-12, rtol=0)
            # The body frame is the vehicle pose.
            body = data.oMf[model.getFrameId(BODY_LINK)]
            np.testing.assert_allclose(body.rotation, R_b, atol=1e-12, rtol=0)
            np.testing.assert_allclose(body.translation, xi[:3], atol=1e-12, rtol=0)
            # Link i's frame is DH frame i-1 rotated by q_i + theta0_i about its z axis.
            for i, name in enumerate(LINK_NAMES):
                theta = xi[6 + i] + params.arm.dh[i][1]
                exp_link = chain[i] @ homog(rz(theta))
                got_link = data.oMf[model.getFrameId(name)]
                np.testing.assert_allclose(got_link.homogeneous, exp_link, atol=1e-12, rtol=0)


@pytest.mark.parametrize("params", vehicles(), ids=["default", "generic_dh_a", "generic_dh_b"])
def test_mass_distribution_and_centre_of_mass(params, rng):
    """Masses as in vehicle.toml, each link's CoG at the middle of its DH segment."""
    model = build_plant_model(params)
    data = model.createData()
    assert pin.computeTotalMass(model) == pytest.approx(params.total_mass_kg, rel=1e-14)
    assert params.total_mass_kg == pytest.approx(params.body.mass_kg + sum(params.arm.link_mass_kg))
    body_joint = model.frames[model.getFrameId(BODY_LINK)].parentJoint
    np.testing.assert_allclose(model.inertias[body_joint].mass, params.body.mass_kg, rtol=1e-14)
    for _ in range(4):
        xi = random_xi(rng)
        chain = dh_chain(params, xi[:3], R_zyx(*xi[3:6]), xi[6:])
        mom = params.body.mass_kg * xi[:3]
        for i in range(N_JOINTS):
            mom = mom + params.arm.link_mass_kg[i] * (chain[i][:3, 3] + chain[i + 1][:3, 3]) / 2
        c = pin.centerOfMass(model, data, ff_config(xi))
        np.testing.assert_allclose(c, mom / params.total_mass_kg, atol=1e-12, rtol=0)


def test_shipped_urdf_equals_generated(vehicle):
    assert SHIPPED_URDF.read_text() == urdf_text(vehicle)


def test_urdf_changes_with_parameters(vehicle, rng):
    other = perturbed_vehicle(rng)
    assert urdf_text(other) != urdf_text(vehicle)


# --------------------------------------------------------------------------------------
# xi model vs free-flyer: mass matrix, kinetic energy, nonlinear effects

def test_xi_mass_matrix_is_free_flyer_mapped(vehicle, rng):
    ff, xim = build_plant_model(vehicle), build_xi_model(vehicle)
    dff, dxi = ff.createData(), xim.createData()
    for _ in range(N_RANDOM):
        xi = random_xi(rng)
        M_xi = sym(pin.crba(xim, dxi, xi))
        M_ff = sym(pin.crba(ff, dff, ff_config(xi)))
        S = S_matrix(xi)
        np.testing.assert_allclose(M_xi, S.T @ M_ff @ S, atol=1e-12, rtol=0)
        np.testing.assert_allclose(M_xi, M_xi.T, atol=0, rtol=0)
        assert np.linalg.eigvalsh(M_xi).min() > 0
        for _ in range(3):
            xi_dot = rng.normal(size=11)
            v = S @ xi_dot
            e_xi = pin.computeKineticEnergy(xim, dxi, xi, xi_dot)
            e_ff = pin.computeKineticEnergy(ff, dff, ff_config(xi), v)
            assert e_xi == pytest.approx(0.5 * xi_dot @ M_xi @ xi_dot, rel=1e-12)
            assert e_xi == pytest.approx(e_ff, rel=1e-12)


def test_kinetic_energy_from_independent_link_velocities(rng):
    """0.5 xi_dot^T M(xi) xi_dot equals sum 0.5 m |v_G|^2 + 0.5 w^T I_G w over the bodies,
    with v_G and w from finite differences of the DH chain (isotropic link inertia about
    the mid-segment CoG, body inertia diagonal about the body origin)."""
    params = perturbed_vehicle(rng)
    xim = build_xi_model(params)
    dxi = xim.createData()
    arm = params.arm

    def poses(xi):
        R_b = R_zyx(*xi[3:6])
        chain = dh_chain(params, xi[:3], R_b, xi[6:])
        out = [(xi[:3].copy(), R_b)]
        for i in range(N_JOINTS):
            out.append(((chain[i][:3, 3] + chain[i + 1][:3, 3]) / 2, chain[i][:3, :3] @ rz(xi[6 + i] + arm.dh[i][1])))
        return out

    masses = [params.body.mass_kg, *arm.link_mass_kg]
    inertias = [np.diag(params.body.inertia_diag_kg_m2)] + [I * np.eye(3) for I in arm.link_inertia_kg_m2]
    h = 1e-6
    for _ in range(4):
        xi = random_xi(rng)
        xi_dot = rng.normal(size=11)
        plus, minus, now = poses(xi + h * xi_dot), poses(xi - h * xi_dot), poses(xi)
        energy = 0.0
        for (pp, Rp), (pm, Rm), (_p0, R0), m, I_body in zip(plus, minus, now, masses, inertias):
            v = (pp - pm) / (2 * h)
            w_world = pin.log3(Rp @ Rm.T) / (2 * h)
            w_local = R0.T @ w_world
            energy += 0.5 * m * v @ v + 0.5 * w_local @ I_body @ w_local
        M = sym(pin.crba(xim, dxi, xi))
        assert 0.5 * xi_dot @ M @ xi_dot == pytest.approx(energy, rel=1e-8)


def test_xi_nonlinear_effects_and_gravity_are_free_flyer_mapped(vehicle, rng):
    """h_xi = S^T (M_ff S_dot xi_dot + h_ff(v)), v = S xi_dot; g_xi = S^T g_ff."""
    ff, xim = build_plant_model(vehicle), build_xi_model(vehicle)
    dff, dxi = ff.createData(), xim.createData()
    for _ in range(N_RANDOM):
        xi = random_xi(rng)
        xi_dot = rng.normal(size=11)
        S = S_matrix(xi)
        q_ff, v = ff_config(xi), S @ xi_dot
        M_ff = sym(pin.crba(ff, dff, q_ff))
        h_ff = pin.nonLinearEffects(ff, dff, q_ff, v)
        h_xi = pin.nonLinearEffects(xim, dxi, xi, xi_dot)
        np.testing.assert_allclose(h_xi, S.T @ (M_ff @ S_dot(xi, xi_dot) @ xi_dot + h_ff),
                                   atol=1e-7, rtol=0)
        g_xi = pin.computeGeneralizedGravity(xim, dxi, xi)
        g_ff = pin.computeGeneralizedGravity(ff, dff, q_ff)
        np.testing.assert_allclose(g_xi, S.T @ g_ff, atol=1e-12, rtol=0)
        # Gravity on the position coordinates is the total weight, world z up.
        np.testing.assert_allclose(g_xi[:3], [0.0, 0.0, vehicle.total_mass_kg * vehicle.gravity_m_s2],
                                   atol=1e-12, rtol=0)


def test_nominal_model_dynamics_scaling(vehicle, rng):
    exact = NominalModel(vehicle)
    scaled = NominalModel(vehicle, inertia_scale=0.9)
    scaled_g = NominalModel(vehicle, inertia_scale=0.9, scale_gravity=True)
    xim = build_xi_model(vehicle)
    d = xim.createData()
    for _ in range(3):
        xi, xi_dot = random_xi(rng), rng.normal(size=11)
        M, h = exact.dynamics(xi, xi_dot)
        np.testing.assert_allclose(M, sym(pin.crba(xim, d, xi)), atol=1e-14, rtol=0)
        np.testing.assert_allclose(h, pin.nonLinearEffects(xim, d, xi, xi_dot), atol=1e-12, rtol=0)
        g = pin.computeGeneralizedGravity(xim, d, xi)
        Ms, hs = scaled.dynamics(xi, xi_dot)
        np.testing.assert_allclose(Ms, 0.9 * M, atol=1e-14, rtol=0)
        np.testing.assert_allclose(hs, 0.9 * (h - g) + g, atol=1e-12, rtol=0)
        Mg, hg = scaled_g.dynamics(xi, xi_dot)
        np.testing.assert_allclose(Mg, 0.9 * M, atol=1e-14, rtol=0)
        np.testing.assert_allclose(hg, 0.9 * h, atol=1e-12, rtol=0)
        # build_xi_model's inertia_scale scales every mass and inertia.
        xs = build_xi_model(vehicle, inertia_scale=0.9)
        np.testing.assert_allclose(sym(pin.crba(xs, xs.createData(), xi)), 0.9 * M, atol=1e-14, rtol=0)


# --------------------------------------------------------------------------------------
# eq. (13): the body wrench as a generalized force in xi; eq. (31) its inverse

def u_eq13(xi, f_z, mu_b, tau_q):
    R = R_zyx(*xi[3:6])
    T = T_map(xi[3], xi[4])
    return np.concatenate([R @ [0.0, 0.0, f_z], T.T @ R @ mu_b, tau_q])


def test_eq13_generalized_force_by_forward_dynamics(vehicle, rng):
    """aba(free-flyer, [0,0,f_z, mu_b, tau]) and aba(xi model, u of eq. 13) describe the same
    motion: a_ff = S xi_ddot + S_dot xi_dot."""
    ff, xim = build_plant_model(vehicle), build_xi_model(vehicle)
    dff, dxi = ff.createData(), xim.createData()
    for k in range(N_RANDOM):
        xi = random_xi(rng)
        xi_dot = np.zeros(11) if k < 2 else rng.normal(size=11)
        f_z = rng.uniform(5.0, 40.0)
        mu_b = rng.normal(size=3)
        tau_q = rng.normal(scale=0.5, size=N_JOINTS)
        S = S_matrix(xi)
        a_ff = pin.aba(ff, dff, ff_config(xi), S @ xi_dot,
                       np.concatenate([[0.0, 0.0, f_z], mu_b, tau_q]))
        xi_ddot = pin.aba(xim, dxi, xi, xi_dot, u_eq13(xi, f_z, mu_b, tau_q))
        np.testing.assert_allclose(a_ff, S @ xi_ddot + S_dot(xi, xi_dot) @ xi_dot,
                                   atol=1e-6, rtol=1e-8)


def test_eq13_generalized_force_by_body_jacobian(vehicle, rng):
    """u = J_body(xi)^T [f_body; mu_body], J_body the LOCAL Jacobian of the body frame."""
    xim = build_xi_model(vehicle)
    d = xim.createData()
    fid = xim.getFrameId(BODY_LINK)
    for _ in range(N_RANDOM):
        xi = random_xi(rng)
        f_z, mu_b = rng.uniform(1.0, 40.0), rng.normal(size=3)
        J = pin.computeFrameJacobian(xim, d, xi, fid, pin.LOCAL)
        u = J.T @ np.concatenate([[0.0, 0.0, f_z], mu_b])
        np.testing.assert_allclose(u, u_eq13(xi, f_z, mu_b, np.zeros(N_JOINTS)), atol=1e-12, rtol=0)


def test_eqs_23_30_33_are_the_printed_block_forms(vehicle, rng):
    """(23), (30), (33) as rows of M alpha + h equal the paper's block sums."""
    from quadarm_sitl.controller.arm import joint_torque
    from quadarm_sitl.controller.attitude import torque_demand
    from quadarm_sitl.controller.position import force_demand
    P, PHI, Q = slice(0, 3), slice(3, 6), slice(6, 11)
    model = NominalModel(vehicle, 0.9)
    for _ in range(N_RANDOM):
        M, h = model.dynamics(random_xi(rng), rng.normal(size=11))
        a_p, a_phi, a_q = rng.normal(size=3), rng.normal(size=3), rng.normal(size=5)
        alpha = np.concatenate([a_p, a_phi, a_q])
        u_mu = M[P, PHI].T @ a_p + M[PHI, PHI] @ a_phi + M[PHI, Q] @ a_q + h[PHI]     # (30)
        tau = M[P, Q].T @ a_p + M[PHI, Q].T @ a_phi + M[Q, Q] @ a_q + h[Q]            # (33)
        np.testing.assert_allclose(torque_demand(M, h, alpha), u_mu, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(joint_torque(M, h, alpha), tau, rtol=1e-12, atol=1e-12)
        u_f = M[P, P] @ a_p + M[P, 3] * a_phi[0] + M[P, Q] @ a_q + h[P]                # (23)
        alpha[4:6] = 0.0
        np.testing.assert_allclose(force_demand(M, h, alpha), u_f, rtol=1e-12, atol=1e-12)
        alpha[4] = 1.0
        with pytest.raises(ValueError, match="alpha_theta = alpha_phi = 0"):
            force_demand(M, h, alpha)


def test_body_rate_map_is_R_transpose_T(rng):
    from quadarm_iface.frames import body_rate_map
    for _ in range(20):
        euler = np.array([rng.uniform(-math.pi, math.pi), *rng.uniform(-1.4, 1.4, 2)])
        np.testing.assert_allclose(body_rate_map(euler), R_zyx(*euler).T @ T_map(*euler[:2]),
                                   atol=1e-15, rtol=0)


def test_eq31_body_torque_inverts_eq13(rng):
    for _ in range(20):
        euler = np.array([rng.uniform(-math.pi, math.pi), *rng.uniform(-1.4, 1.4, 2)])
        mu_b = rng.normal(size=3)
        u_mu = T_map(euler[0], euler[1]).T @ R_zyx(*euler) @ mu_b
        np.testing.assert_allclose(body_torque(u_mu, euler), mu_b, atol=1e-12, rtol=0)


# --------------------------------------------------------------------------------------
# eq. (15) N, eq. (32) allocation, the plant's rotor model

def test_allocation_matrix_structure(vehicle):
    l, c = vehicle.rotors.arm_length_m, vehicle.rotors.drag_to_thrust_m
    assert c == pytest.approx(vehicle.rotors.drag_coeff_n_m_s2 / vehicle.rotors.thrust_coeff_n_s2)
    assert (l, c) == pytest.approx((0.25, 0.025))
    N = allocation_matrix(l, c)
    np.testing.assert_array_equal(N, [[1, 1, 1, 1], [0, l, 0, -l], [-l, 0, l, 0], [c, -c, c, -c]])


def independent_wrench(l, c, f):
    """Rotors at +x, +y, -x, -y (numbered 1..4), thrust along z_b; yaw drag +c for 1, 3."""
    positions = np.array([[l, 0, 0], [0, l, 0], [-l, 0, 0], [0, -l, 0]], float)
    mu = sum(np.cross(r, [0.0, 0.0, fi]) for r, fi in zip(positions, f))
    mu = mu + np.array([0.0, 0.0, c * (f[0] - f[1] + f[2] - f[3])])
    return float(np.sum(f)), mu


def test_allocation_matrix_matches_rotor_geometry(vehicle, rng):
    l, c = vehicle.rotors.arm_length_m, vehicle.rotors.drag_to_thrust_m
    N = allocation_matrix(l, c)
    for _ in range(10):
        f = rng.uniform(0.0, 10.0, 4)
        f_z, mu = independent_wrench(l, c, f)
        np.testing.assert_allclose(N @ f, [f_z, *mu], atol=1e-13, rtol=0)


def test_rotor_allocation_inverts_N(vehicle, rng):
    alloc = RotorAllocation(vehicle.rotors)
    N = allocation_matrix(vehicle.rotors.arm_length_m, vehicle.rotors.drag_to_thrust_m)
    for _ in range(20):
        f_z, mu = rng.uniform(0.0, 50.0), rng.normal(size=3)
        f = alloc(f_z, mu)
        assert f.shape == (4,)
        np.testing.assert_allclose(N @ f, [f_z, *mu], atol=1e-12, rtol=0)
    # Hover: equal thrusts.
    np.testing.assert_allclose(alloc(20.0, np.zeros(3)), np.full(4, 5.0), atol=1e-13, rtol=0)


def test_rotor_model_wrench_and_lag(vehicle, rng):
    rm = RotorModel(vehicle.rotors)
    for _ in range(10):
        f = rng.uniform(0.0, 10.0, 4)
        w = rm.wrench(f)
        f_z, mu = w[0], w[1:]
        ez, emu = independent_wrench(vehicle.rotors.arm_length_m, vehicle.rotors.drag_to_thrust_m, f)
        assert f_z == pytest.approx(ez, abs=1e-13)
        np.testing.assert_allclose(mu, emu, atol=1e-13, rtol=0)
    # Ideal rotor: thrust = command.
    np.testing.assert_array_equal(rm.over_step(np.array([1.0, 2.0, 3.0, 4.0]), 1e-3)[2], [1, 2, 3, 4])
    # First-order lag: exact over the step, towards the command as given (the limits act
    # once, in the failsafe, before the plant).
    rotors = dataclasses.replace(vehicle.rotors, motor_time_constant_up_s=0.05,
                                 motor_time_constant_down_s=0.05)
    lag = RotorModel(rotors)
    lag.reset(np.zeros(4))
    command = np.array([4.0, 4.0, 8.0, -3.0])
    out = lag.over_step(command, 0.05)[2]
    np.testing.assert_allclose(out, command * (1 - math.exp(-1.0)), rtol=1e-14)


# --------------------------------------------------------------------------------------
# eqs. (24)-(27)

def test_thrust_and_tilt_round_trip(rng):
    for _ in range(200):
        f_z = rng.uniform(0.1, 60.0)
        psi = rng.uniform(-math.pi, math.pi)
        theta, phi = rng.uniform(-1.2, 1.2, 2)
        u_f = R_zyx(psi, theta, phi) @ [0.0, 0.0, f_z]
        fz_r, theta_r, phi_r = thrust_and_tilt(u_f, psi)
        assert fz_r == pytest.approx(f_z, rel=1e-13)
        assert theta_r == pytest.approx(theta, abs=1e-12)
        assert phi_r == pytest.approx(phi, abs=1e-12)
    assert thrust_and_tilt(np.zeros(3), 0.3) == (0.0, 0.0, 0.0)


# --------------------------------------------------------------------------------------
# eq. (10): J_zeta, J_sigma

def test_ee_jacobian_columns_against_finite_differences(vehicle, rng):
    model = NominalModel(vehicle)
    assert sorted([*ZETA_COLS, *SIGMA_COLS]) == list(range(11))
    zeta, sigma = rng.normal(size=9), rng.normal(size=2)
    xi = xi_from(zeta, sigma)
    np.testing.assert_array_equal(xi[ZETA_COLS], zeta)
    np.testing.assert_array_equal(xi[SIGMA_COLS], sigma)
    h = 1e-6
    for _ in range(N_RANDOM):
        xi = random_xi(rng)
        p_e, R_e, J = model.ee_pose_jacobian(xi)
        assert J.shape == (6, 11)
        chain = dh_chain(vehicle, xi[:3], R_zyx(*xi[3:6]), xi[6:])
        np.testing.assert_allclose(p_e, chain[-1][:3, 3], atol=1e-12, rtol=0)
        np.testing.assert_allclose(R_e, chain[-1][:3, :3], atol=1e-12, rtol=0)
        J_fd = np.zeros((6, 11))
        for i in range(11):
            e = np.zeros(11)
            e[i] = h
            pp, Rp, _ = model.ee_pose_jacobian(xi + e)
            pm, Rm, _ = model.ee_pose_jacobian(xi - e)
            J_fd[:3, i] = (pp - pm) / (2 * h)
            J_fd[3:, i] = pin.log3(Rp @ Rm.T) / (2 * h)
        np.testing.assert_allclose(J[:, ZETA_COLS], J_fd[:, ZETA_COLS], atol=1e-6, rtol=0)
        np.testing.assert_allclose(J[:, SIGMA_COLS], J_fd[:, SIGMA_COLS], atol=1e-6, rtol=0)
        # The returned arrays are the caller's (a later call does not overwrite them).
        J_copy = J.copy()
        model.ee_pose_jacobian(random_xi(rng))
        np.testing.assert_array_equal(J, J_copy)


# --------------------------------------------------------------------------------------
# Solves: Eigen's LU and Cholesky, and a singular matrix named (the CLIK (16), eq. 31)

def test_solves_match_numpy_for_regular_matrices(rng):
    for n in (3, 6):
        for _ in range(20):
            a, b = rng.normal(size=(n, n)), rng.normal(size=n)
            x = np.linalg.solve(a, b)
            tol = 1e-12 * np.linalg.cond(a) * np.linalg.norm(x)
            np.testing.assert_allclose(solve(a, b, "a"), x, rtol=0, atol=tol)
            spd = a @ a.T
            x = np.linalg.solve(spd, b)
            tol = 1e-12 * np.linalg.cond(spd) * np.linalg.norm(x)
            np.testing.assert_allclose(solve_spd(spd, b, "a a^T"), x, rtol=0, atol=tol)


def test_solves_name_a_singular_matrix_instead_of_returning_nan():
    a = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]])   # row 2 = 2 row 1
    with pytest.raises(SingularMatrixError, match=r"^the CLIK's matrix is singular \(Eigen's "
                       r"full-pivoting LU finds rank 2\); matrix:\n\[\[1"):
        solve(a, np.ones(3), "the CLIK's matrix")
    with pytest.raises(SingularMatrixError, match=r"^J J\^T is singular \(Eigen's Cholesky"):
        J = np.array([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 1.0, 2.0]])
        solve_spd(J @ J.T, np.ones(3), "J J^T")          # no motion along the 2nd row
    assert issubclass(SingularMatrixError, np.linalg.LinAlgError)


class _NoRollModel:
    """The nominal model with the EE's world-x angular row of the Jacobian zeroed: no
    coordinate of zeta can roll the EE, so J_zeta J_zeta^T is exactly singular."""

    def __init__(self, model):
        self.model = model

    def ee_pose_jacobian(self, xi):
        p, R, J = self.model.ee_pose_jacobian(xi)
        J = J.copy()
        J[3, :] = 0.0
        return p, R, J


def test_clik_at_a_singularity_raises_naming_the_matrix_and_the_configuration(vehicle):
    model = NominalModel(vehicle)
    zeta = np.array([0.1, -0.2, 1.0, 0.3, -1.5, -1.4, 1.6, 0.2, -0.1])
    sigma = np.array([0.05, -0.02])
    x_d = np.array([0.2, -0.1, 0.8, 0.3, 0.1, 0.0])
    regular = Clik(model, 50.0, 0.004)
    regular.zeta_r = zeta.copy()
    _, zeta_r_dot, _ = regular.step(x_d, np.zeros(6), sigma, None)
    J_zeta = model.ee_pose_jacobian(xi_from(zeta, sigma))[2][:, ZETA_COLS]
    rhs = 50.0 * regular.error
    R_e = model.ee_pose_jacobian(xi_from(zeta, sigma))[1]
    rhs[3:] = euler_rate_map(zyx_from_rotation(R_e)) @ rhs[3:]          # T_A of eq. (16)
    np.testing.assert_allclose(zeta_r_dot, J_zeta.T @ np.linalg.solve(J_zeta @ J_zeta.T, rhs),
                               rtol=1e-12, atol=1e-12)
    singular = Clik(_NoRollModel(model), 50.0, 0.004)
    singular.zeta_r = zeta.copy()
    with pytest.raises(ClikSingularityError, match=(
            r"^CLIK \(eq\. 16\): J_zeta J_zeta\^T is singular \(J_zeta of rank 5 < 6: a "
            r"kinematic singularity.*\) at p_b = \[0\.1, -0\.2, 1\] m, "
            r"\[psi, theta, phi\] = \[0\.3, 0\.05, -0\.02\] rad, "
            r"q = \[-1\.5, -1\.4, 1\.6, 0\.2, -0\.1\] rad$")) as err:
        singular.step(x_d, np.zeros(6), sigma, None)
    assert isinstance(err.value, SingularMatrixError)
    assert np.array_equal(singular.zeta_r, zeta)          # nothing advanced


def test_eq31_at_the_euler_singularity_raises_naming_it():
    # cos(pi/2) is 6e-17 in floating point: the LU finds the rate map singular to working
    # precision
    with pytest.raises(SingularMatrixError, match=r"^eq\. \(31\): T\(phi_b\)\^T is singular "
                       r"at \[psi, theta, phi\] = \[0\.2, 1\.570796, 0\.1\] rad \(theta = "
                       r"\+-pi/2: the singularity of the ZYX Euler angles\)$"):
        body_torque(np.ones(3), [0.2, math.pi / 2, 0.1])


def test_mass_matrix_norms_of_fig10(vehicle, rng):
    model = NominalModel(vehicle)
    for _ in range(4):
        M, _ = model.dynamics(random_xi(rng), rng.normal(size=11))
        M0 = np.array(M)
        M0[0:3, 4:6] = 0.0          # theta, phi columns of M_pphi ...
        M0[4:6, 0:3] = 0.0          # ... and the rows of M_pphi^T
        norm, norm0 = mass_matrix_norms(M)
        assert norm == pytest.approx(math.sqrt(sum(float(x) ** 2 for x in M.ravel())), rel=1e-15)
        assert norm0 == pytest.approx(math.sqrt(sum(float(x) ** 2 for x in M0.ravel())), rel=1e-15)
        assert norm0 < norm


# --------------------------------------------------------------------------------------
# The plant

def test_plant_conserves_energy_and_momentum_without_gravity(vehicle, rng):
    params = dataclasses.replace(vehicle, gravity_m_s2=0.0)
    plant = Plant(params, plant_rate_hz=1000.0)
    plant.reset([0.3, -0.2, 1.0], [0.4, 0.2, -0.3], [0.2, -0.5, 0.7, 0.1, -0.4])
    plant.v = np.concatenate([rng.normal(scale=0.5, size=6), rng.normal(scale=1.0, size=N_JOINTS)])
    model, data = plant.model, plant.model.createData()

    def energy_momentum():
        e = pin.computeKineticEnergy(model, data, plant.q, plant.v)
        hg = pin.computeCentroidalMomentum(model, data, plant.q, plant.v)
        return e, hg.linear.copy(), hg.angular.copy()

    e0, l0, a0 = energy_momentum()
    c0 = pin.centerOfMass(model, data, plant.q).copy()
    plant.step(np.zeros(4), np.zeros(N_JOINTS), 1.0)
    assert plant.t_s == pytest.approx(1.0)
    e1, l1, a1 = energy_momentum()
    assert e0 > 0.1
    assert abs(e1 - e0) / e0 < 1e-10
    # World-frame momenta: their drift (~4e-9 relative here) comes from the base-pose error
    # of the integrator (see the xfail below); a fourth-order step would give ~1e-14.
    np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-7 * np.linalg.norm(l0))
    np.testing.assert_allclose(a1, a0, rtol=0, atol=1e-7 * np.linalg.norm(a0))
    # The CoM drifts at constant velocity (to the integrator's accuracy in the base pose,
    # see test_plant_integrator_is_fourth_order_in_the_base_pose).
    c1 = pin.centerOfMass(model, data, plant.q)
    np.testing.assert_allclose(c1, c0 + l0 / params.total_mass_kg * 1.0, atol=1e-6, rtol=0)
    assert np.linalg.norm(plant.q[3:7]) == pytest.approx(1.0, abs=1e-12)


def _free_drift_com_error(params, v0, rate_hz):
    plant = Plant(params, plant_rate_hz=rate_hz)
    plant.reset([0.3, -0.2, 1.0], [0.4, 0.2, -0.3], [0.2, -0.5, 0.7, 0.1, -0.4])
    plant.v = v0.copy()
    model, data = plant.model, plant.model.createData()
    c0 = pin.centerOfMass(model, data, plant.q).copy()
    l0 = pin.computeCentroidalMomentum(model, data, plant.q, plant.v).linear.copy()
    plant.step(np.zeros(4), np.zeros(N_JOINTS), 1.0)
    c1 = pin.centerOfMass(model, data, plant.q)
    return float(np.linalg.norm(c1 - c0 - l0 / params.total_mass_kg))


def test_plant_integrator_is_fourth_order_in_the_base_pose(vehicle):
    params = dataclasses.replace(vehicle, gravity_m_s2=0.0)
    rng = np.random.default_rng(1)
    v0 = np.concatenate([rng.normal(scale=0.5, size=6), rng.normal(scale=1.0, size=N_JOINTS)])
    # At 50 and 100 Hz the error is well above the round-off floor (~1e-11 m over 1 s at
    # 250 Hz and above, from dexp^-1 = Jlog6(exp6(w)) of tiny rotations).
    e_coarse = _free_drift_com_error(params, v0, 50.0)
    e_fine = _free_drift_com_error(params, v0, 100.0)
    # A fourth-order method: ratio ~16 (second order: ~4).
    assert e_coarse / e_fine > 10.0, (e_coarse, e_fine)


@pytest.mark.parametrize("case", ["hover", "tilted"])
def test_plant_applies_rotor_wrench(vehicle, case, rng):
    """From rest, over one short step: the change of the centroidal momentum is the impulse
    of the thrust (along z_b at the body origin), the rotor torques and gravity."""
    h = 1e-5                      # one plant step: the O(h^2) terms stay below 1e-7
    plant = Plant(vehicle, plant_rate_hz=1.0 / h)
    m, g = vehicle.total_mass_kg, vehicle.gravity_m_s2
    if case == "hover":
        euler, f = np.zeros(3), np.full(4, m * g / 4)
    else:
        euler, f = np.array([0.7, 0.3, -0.4]), rng.uniform(2.0, 9.0, 4)
    q_joint = np.array([-1.2, -1.0, 1.3, 0.4, 0.2])
    plant.reset([0.1, 0.2, 1.5], euler, q_joint, rotor_thrust_n=f)
    model, data = plant.model, plant.model.createData()
    q0 = plant.q.copy()
    c0 = pin.centerOfMass(model, data, q0).copy()
    plant.step(f, np.zeros(N_JOINTS), h)
    assert plant.t_s == pytest.approx(h)
    hg = pin.computeCentroidalMomentum(model, data, plant.q, plant.v)

    R = R_zyx(*euler)
    f_z, mu_b = independent_wrench(vehicle.rotors.arm_length_m, vehicle.rotors.drag_to_thrust_m, f)
    force = R @ [0.0, 0.0, f_z]
    lin = (force - [0.0, 0.0, m * g]) * h
    ang = (np.cross(q0[:3] - c0, force) + R @ mu_b) * h
    np.testing.assert_allclose(hg.linear, lin, atol=1e-7 * np.linalg.norm(lin) + 1e-15, rtol=0)
    np.testing.assert_allclose(hg.angular, ang, atol=1e-7 * np.linalg.norm(ang), rtol=0)
    if case == "hover":
        # Thrust = total weight: the CoM does not accelerate (whatever the arm does).
        np.testing.assert_allclose(hg.linear, 0.0, atol=1e-15, rtol=0)
    truth = plant.truth()
    np.testing.assert_allclose(truth.rotor_thrust_n, f)
    np.testing.assert_allclose(truth.q_joint_rad, plant.q[7:])


def test_plant_truth_is_consistent(vehicle, rng):
    plant = Plant(vehicle)
    euler = np.array([0.5, -0.3, 0.8])
    plant.reset([1.0, 2.0, 3.0], euler, [0.1, 0.2, 0.3, 0.4, 0.5])
    plant.v = rng.normal(size=11)
    t = plant.truth()
    R = R_zyx(*euler)
    np.testing.assert_allclose(t.euler_zyx_rad, euler, atol=1e-12, rtol=0)
    np.testing.assert_allclose(t.v_world_m_s, R @ plant.v[:3], atol=1e-12, rtol=0)
    chain = dh_chain(vehicle, np.array([1.0, 2.0, 3.0]), R, [0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(t.ee_p_world_m, chain[-1][:3, 3], atol=1e-12, rtol=0)
    np.testing.assert_allclose(t.ee_R_world, chain[-1][:3, :3], atol=1e-12, rtol=0)


def test_the_failsafe_saturates_to_the_vehicles_limits_once():
    """The one place a limit acts: thrust per rotor to [thrust_min_n, thrust_max_n], joint
    torque to joint_torque_limit_nm, counted once per command; within them, the command
    itself goes on to the plant."""
    from quadarm_iface.types import Commands
    from quadarm_sitl.config import load_run_config
    from quadarm_sitl.flight.failsafe import Failsafe
    cfg = load_run_config()
    v = cfg.vehicle
    failsafe = Failsafe(cfg, 0.0)
    within = Commands(np.array([1.0, 2.0, 3.0, 4.0]), np.full(N_JOINTS, 0.1))
    assert failsafe.saturate(within) is within
    beyond = Commands(np.array([150.0, -150.0, 3.0, 4.0]),
                      np.array([1.0, -5.0, 0.1, 0.0, 0.0]))
    out = failsafe.saturate(beyond)
    np.testing.assert_array_equal(out.rotor_thrust_n, [v.rotors.thrust_max_n,
                                                       v.rotors.thrust_min_n, 3.0, 4.0])
    limit = v.arm.joint_torque_limit_nm
    np.testing.assert_array_equal(out.joint_torque_nm, [limit, -limit, 0.1, 0.0, 0.0])
    assert failsafe.saturated_commands == 1


# --------------------------------------------------------------------------------------
# Frames

def test_rotation_from_zyx_and_back(rng):
    for _ in range(50):
        psi, theta, phi = rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)
        R = rotation_from_zyx([psi, theta, phi])
        np.testing.assert_allclose(R, R_zyx(psi, theta, phi), atol=1e-15, rtol=0)
        np.testing.assert_allclose(R, pin.rpy.rpyToMatrix(phi, theta, psi), atol=1e-14, rtol=0)
        np.testing.assert_allclose(zyx_from_rotation(R), [psi, theta, phi], atol=1e-12, rtol=0)
    # Any rotation comes back to itself through the angles.
    for _ in range(20):
        R = pin.exp3(rng.normal(size=3))
        np.testing.assert_allclose(rotation_from_zyx(zyx_from_rotation(R)), R, atol=1e-12, rtol=0)


def test_euler_rate_map_against_finite_differences(rng):
    h = 1e-6
    for _ in range(30):
        euler = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)])
        rate = rng.normal(size=3)
        Rp, Rm = rotation_from_zyx(euler + h * rate), rotation_from_zyx(euler - h * rate)
        omega_fd = pin.log3(Rp @ Rm.T) / (2 * h)
        R_dot = (R_zyx(*(euler + h * rate)) - R_zyx(*(euler - h * rate))) / (2 * h)
        omega_vee = vee(R_dot @ R_zyx(*euler).T)
        T = euler_rate_map(euler)
        np.testing.assert_allclose(T @ rate, omega_fd, atol=1e-8, rtol=0)
        np.testing.assert_allclose(T @ rate, omega_vee, atol=1e-8, rtol=0)


def test_wrap_angle():
    a = np.array([-3 * math.pi, -math.pi, 0.0, 1.0, math.pi, 7.0])
    w = wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12, rtol=0)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12, rtol=0)
