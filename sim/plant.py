"""The plant: Pelican + arm rigid-body dynamics, integrated with RK4 on Pinocchio's free-flyer.

State: q = [p_world (3), quat_xyzw (4), q_joint (5)], v = [v_body (3), w_body (3), qd (5)]
(Pinocchio's free-flyer convention: the root velocity is the body's spatial velocity in
the body frame). Inputs: 4 rotor thrusts through N (eq. 15), giving the body wrench
[0, 0, f_z; mu_b] at the vehicle CoM, and the 5 joint torques; and, when the scenario has a
world (sim.world: wind and drag, payload, surface, pushes), the world's generalized forces
at every RK4 stage.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from quadarm_iface.frames import rotation_from_zyx, zyx_from_rotation

from .description import EE_FRAME, LINK_NAMES, build_plant_model
from .rotors import RotorModel
from .vehicle import N_JOINTS, VehicleParams
from .world import World, WorldState
from .world_spec import WorldSpec


class PlantTruth(NamedTuple):
    """Ground truth at one instant (world z-up, body FLU); immutable, made every tick."""
    t_s: float
    p_world_m: np.ndarray
    euler_zyx_rad: np.ndarray
    v_world_m_s: np.ndarray
    omega_body_rad_s: np.ndarray
    q_joint_rad: np.ndarray
    qd_joint_rad_s: np.ndarray
    ee_p_world_m: np.ndarray
    ee_R_world: np.ndarray
    ee_euler_zyx_rad: np.ndarray   # of ee_R_world, once a tick for the metrics and the log
    rotor_thrust_n: np.ndarray


class Plant:
    def __init__(self, params: VehicleParams, plant_rate_hz: float = 1000.0,
                 world: WorldSpec | None = None, seed: int = 0):
        self.params = params
        self.model = build_plant_model(params)
        self.data = self.model.createData()
        self.ee_frame_id = self.model.getFrameId(EE_FRAME)
        self.dt_s = 1.0 / plant_rate_hz
        self.rotors = RotorModel(params.rotors)
        self.q = pin.neutral(self.model)
        self.v = np.zeros(self.model.nv)
        self.t_s = 0.0
        self._tau = np.zeros(self.model.nv)
        # an empty world is none at all: the paper's model, at no cost
        self.world = (None if world is None or world.empty else
                      World(world, self.model, self.ee_frame_id, params, self.dt_s, seed))
        self._world_step_t: float | None = None

    def reset(self, p_world_m, euler_zyx_rad, q_joint_rad, rotor_thrust_n=None) -> None:
        R = rotation_from_zyx(euler_zyx_rad)
        quat = pin.Quaternion(R)
        self.q = np.concatenate([np.asarray(p_world_m, float), quat.coeffs(),
                                 np.asarray(q_joint_rad, float)])
        self.v = np.zeros(self.model.nv)
        self.t_s = 0.0
        # The flight starts at rest in hover: the rotors already give the weight's share
        # (with a motor lag, rotors starting from 0 N would drop the vehicle first).
        self.rotors.reset(np.full(4, self.params.hover_thrust_n) if rotor_thrust_n is None
                          else rotor_thrust_n)

    def _accel(self, q: np.ndarray, v: np.ndarray, wrench_body: np.ndarray) -> np.ndarray:
        """Forward dynamics (Pinocchio's ABA) with the body wrench [0, 0, f_z; mu_b] of eq.
        (15) as the free-flyer's generalized force, the held joint torques and the world's
        generalized force at (q, v)."""
        self._tau[2:6] = wrench_body
        if self.world is None:
            return pin.aba(self.model, self.data, q, v, self._tau)
        tau = self._tau + self.world.generalized_force(q, v)
        return pin.aba(self.model, self.data, q, v, tau)

    def begin_world_step(self) -> None:
        """The world over the plant step from t_s, at the plant's state: the gusts' next
        draw from their random stream, the pushes that act, the payload put on or taken
        off. Its owner (the flight loop) calls it once a tick, before `world_state`;
        `step` begins each step of its own not begun yet, and a second call for the same
        step does nothing."""
        if self.world is not None and self._world_step_t != self.t_s:
            self.world.begin_step(self.t_s, self.q, self.v, self.rotors.thrust_n)
            self._world_step_t = self.t_s

    def world_state(self) -> WorldState | None:
        """What the world does over the step from t_s, as `begin_world_step` began it
        (None without a world): the wind, drag, contact and pushes, and the payload held."""
        if self.world is None:
            return None
        if self._world_step_t != self.t_s:
            raise RuntimeError(f"Plant.world_state at t = {self.t_s:g} s before "
                               "begin_world_step: the world's step is not begun")
        return self.world.state

    @staticmethod
    def _to_tangent_at_q(w: np.ndarray, v_at: np.ndarray) -> np.ndarray:
        """The velocity v_at, given at integrate(q, w), as a rate of w: dexp_w^-1 v_at.

        For the free-flyer, integrate is q * exp6(w); the inverse of its Jacobian in w,
        Jexp6(w)^-1, is Jlog6(exp6(w)) (Pinocchio's closed form); the joints' block is the
        identity."""
        k = v_at.copy()
        k[:6] = pin.Jlog6(pin.exp6(w[:6])) @ v_at[:6]
        return k

    def step(self, rotor_cmd_n: np.ndarray, joint_torque_nm: np.ndarray, duration_s: float) -> None:
        """Hold the commands for `duration_s` (a whole number of plant steps). They come
        saturated to the vehicle's limits (quadarm_sitl.flight.failsafe)."""
        n = max(1, round(duration_s / self.dt_s))
        self._tau[6:] = joint_torque_nm     # saturated to the vehicle's limit (the failsafe)
        command_n = np.asarray(rotor_cmd_n, float)
        wrench = self.rotors.wrench
        h = self.dt_s
        model = self.model
        for _ in range(n):
            # The rotor thrust at the step's start, middle and end (the exact response of
            # the motor lag to the held command), as body wrenches, eq. (15).
            # (Ideal rotors: one thrust, one wrench.)
            self.begin_world_step()
            f0, f_mid, f1 = self.rotors.over_step(command_n, h)
            w0 = wrench(f0)
            w_mid = w0 if f_mid is f0 else wrench(f_mid)
            w1 = w_mid if f1 is f_mid else wrench(f1)
            q, v = self.q, self.v
            # RK4 on the Lie group (Munthe-Kaas form): stage i is taken at
            # q_i = integrate(q, w_i); its velocity v_i, given at q_i, is mapped back to the
            # tangent space at q through dexp^-1 (k_i) before the stages are combined;
            # without it the free-flyer pose is only second-order accurate.
            a1 = self._accel(q, v, w0)
            w2 = h / 2 * v
            v2 = v + h / 2 * a1
            a2 = self._accel(pin.integrate(model, q, w2), v2, w_mid)
            k2 = self._to_tangent_at_q(w2, v2)
            w3 = h / 2 * k2
            v3 = v + h / 2 * a2
            a3 = self._accel(pin.integrate(model, q, w3), v3, w_mid)
            k3 = self._to_tangent_at_q(w3, v3)
            w4 = h * k3
            v4 = v + h * a3
            a4 = self._accel(pin.integrate(model, q, w4), v4, w1)
            k4 = self._to_tangent_at_q(w4, v4)
            self.q = pin.integrate(model, q, h / 6 * (v + 2 * k2 + 2 * k3 + k4))
            self.v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            self.t_s += h

    def frame_tree(self) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
        """(parent, child, translation, quaternion xyzw) of every body relative to its parent:
        world -> body -> link1 ... link5 -> ee, from the last `truth()` (for viewers)."""
        model, data = self.model, self.data
        names = ["world", "body", *LINK_NAMES]
        out = []
        for j in range(1, model.njoints):
            M = data.liMi[j]
            out.append((names[model.parents[j]], names[j], M.translation.copy(),
                        pin.Quaternion(M.rotation).coeffs().copy()))
        ee = model.frames[self.ee_frame_id].placement
        out.append((names[-1], EE_FRAME, ee.translation.copy(),
                    pin.Quaternion(ee.rotation).coeffs().copy()))
        return out

    def truth(self) -> PlantTruth:
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, self.q)
        ee = pin.updateFramePlacement(model, data, self.ee_frame_id)
        R = data.oMi[1].rotation
        return PlantTruth(
            t_s=self.t_s,
            p_world_m=self.q[:3].copy(),
            euler_zyx_rad=zyx_from_rotation(R),
            v_world_m_s=R @ self.v[:3],
            omega_body_rad_s=self.v[3:6].copy(),
            q_joint_rad=self.q[7:7 + N_JOINTS].copy(),
            qd_joint_rad_s=self.v[6:6 + N_JOINTS].copy(),
            ee_p_world_m=ee.translation.copy(),
            ee_R_world=ee.rotation.copy(),
            ee_euler_zyx_rad=zyx_from_rotation(ee.rotation),
            rotor_thrust_n=self.rotors.thrust_n.copy(),
        )
