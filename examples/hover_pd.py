"""A small controller of the quadarm-sitl contract: PD on the vehicle's position and
attitude; the arm orients the end effector by resolved rates on its orientation error and
its joints follow by PD plus gravity compensation. The vehicle carries the EE's position:
its target is the EE reference less the arm's reach. It hovers on a hover scenario and
follows the paper's helix. Written from docs/controllers.md alone; fly it with

    quadarm-sitl run --controller examples/hover_pd.py:HoverPD --transport inproc
    quadarm-sitl run --controller examples/hover_pd.py:HoverPD            # over the wire

Frames: world z-up (ENU), body FLU, ZYX Euler angles [yaw, pitch, roll]; SI units.
"""

from __future__ import annotations

import math

import numpy as np

from quadarm_iface.frames import rot_x, rot_y, rot_z
from quadarm_iface.types import Commands


class RateEstimate:
    """d/dt of a sampled signal: a difference per new sample, low-passed (tau_s)."""

    def __init__(self, n: int, tau_s: float, wrap=()):
        self.rate = np.zeros(n)
        self.tau_s, self.wrap = tau_s, list(wrap)
        self.last = None           # (stamp, value)

    def update(self, stamp: float, value: np.ndarray) -> np.ndarray:
        if self.last is not None and stamp > self.last[0]:
            dt = stamp - self.last[0]
            delta = value - self.last[1]
            for i in self.wrap:                       # angles: the short way round
                delta[i] = (delta[i] + math.pi) % (2 * math.pi) - math.pi
            self.rate += dt / (self.tau_s + dt) * (delta / dt - self.rate)
        if self.last is None or stamp > self.last[0]:
            self.last = (stamp, value.copy())
        return self.rate


class HoverPD:
    POSITION_KP, POSITION_KD = 4.0, 3.5         # 1/s^2, 1/s
    TILT_KP, TILT_KD = 16.0, 8.0                # roll and pitch, per unit of inertia
    YAW_KP, YAW_KD = 4.0, 4.0
    MAX_TILT_RAD = 0.3
    ARM_BANDWIDTH_RAD_S, ARM_DAMPING = 15.0, 1.0
    ORIENTATION_GAIN = 4.0                      # 1/s, the arm's resolved rates

    def __init__(self, vehicle, rates, reference):
        self.v, self.dt, self.reference = vehicle, rates.dt_s, reference
        self.mass = vehicle.total_mass_kg
        self.g = vehicle.gravity_m_s2
        self.J = np.array(vehicle.body.inertia_diag_kg_m2)
        l, c = vehicle.rotors.arm_length_m, vehicle.rotors.drag_to_thrust_m
        # [f_z, mu_x, mu_y, mu_z] = N f   (rotor 1 front, 2 left, 3 back, 4 right)
        self.N_inv = np.linalg.inv(np.array([[1, 1, 1, 1], [0, l, 0, -l],
                                             [-l, 0, l, 0], [c, -c, c, -c]], float))
        self.torque_limit = vehicle.arm.joint_torque_limit_nm
        self.pose_rate = RateEstimate(6, 0.08, wrap=(3,))
        self.joint_rate = RateEstimate(5, 0.02)
        self.start = None          # (vehicle position, yaw, q) at the first step

    # -- the arm: forward kinematics of the DH table, for gravity compensation ----------
    def _arm_frames(self, p_world, euler_zyx, q):
        """Origins and z axes of DH frames 0..5 in the world, and the link CoGs (the
        middle of each DH segment)."""
        a = self.v.arm
        R = rot_z(euler_zyx[0]) @ rot_y(euler_zyx[1]) @ rot_x(euler_zyx[2])
        roll, pitch, yaw = a.base_rpy_body_rad
        R = R @ rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
        o = p_world + rot_z(euler_zyx[0]) @ rot_y(euler_zyx[1]) @ rot_x(euler_zyx[2]) \
            @ np.array(a.base_offset_body_m)
        origins, axes, cogs = [o], [R[:, 2]], []
        for (d, theta0, a_len, alpha), qi in zip(a.dh, q):
            R_i = rot_z(qi + theta0)
            o_next = o + R @ (R_i @ np.array([a_len, 0.0, 0.0]) + np.array([0.0, 0.0, d]))
            R = R @ R_i @ rot_x(alpha)
            cogs.append((o + o_next) / 2)
            o = o_next
            origins.append(o)
            axes.append(R[:, 2])
        return origins, axes, cogs

    def _arm_gravity_and_inertia(self, p_world, euler_zyx, q):
        """The joint torques that hold the arm against gravity, and each joint's inertia
        (what it moves: the links after it, each as a point mass plus its own inertia)."""
        origins, axes, cogs = self._arm_frames(p_world, euler_zyx, q)
        m, inertia = self.v.arm.link_mass_kg, self.v.arm.link_inertia_kg_m2
        weight = np.array([0.0, 0.0, -self.g])
        tau_g, joint_inertia = np.zeros(5), np.zeros(5)
        for j in range(5):
            for i in range(j, 5):
                lever = cogs[i] - origins[j]
                tau_g[j] -= np.cross(axes[j], lever) @ (m[i] * weight)
                joint_inertia[j] += inertia[i] + m[i] * float(lever @ lever)
        return tau_g, joint_inertia

    def _orientation_error(self, euler_d, R_e) -> np.ndarray:
        """e_o = vee of the skew part of R_d R_e^T (world frame), small-angle exact."""
        R_d = rot_z(euler_d[0]) @ rot_y(euler_d[1]) @ rot_x(euler_d[2])
        E = R_d @ R_e.T
        return 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])

    # -- the contract ----------------------------------------------------------------
    def step(self, t_s, meas) -> Commands:
        p, euler, q = meas.p_world_m, meas.euler_zyx_rad, meas.q_joint_rad
        rates = self.pose_rate.update(meas.pose_stamp_s, np.concatenate([p, euler]))
        v, euler_rate = rates[:3], rates[3:]
        q_rate = self.joint_rate.update(meas.joint_stamp_s, q)
        x_d, x_d_dot = self.reference(t_s)
        if self.start is None:
            _, self.arm_inertia = self._arm_gravity_and_inertia(p, euler, q)
            self.start = (x_d[3] - euler[0], q.copy())
            self.q_ref = q.copy()
        yaw_offset, _q_start = self.start
        yaw_d = x_d[3] - yaw_offset

        # the arm orients the EE: resolved rates on the orientation error, damped least
        # squares on the joints' axes (the geometric Jacobian's angular part)
        _, axes, _ = self._arm_frames(p, euler, self.q_ref)
        R_e = self._ee_rotation(euler, self.q_ref)
        J_o = np.array(axes[:5]).T                                  # (3, 5)
        e_o = self._orientation_error(x_d[3:], R_e)
        q_ref_rate = J_o.T @ np.linalg.solve(J_o @ J_o.T + 0.01 * np.eye(3),
                                             self.ORIENTATION_GAIN * e_o)
        self.q_ref = self.q_ref + q_ref_rate * self.dt

        # the vehicle: PD on position with the reference's velocity and acceleration;
        # its target is the EE's less the arm's reach (as if level at the desired yaw)
        level = np.array([yaw_d, 0.0, 0.0])
        lever = self._arm_frames(np.zeros(3), level, self.q_ref)[0][-1]
        p_d, v_d = x_d[:3] - lever, x_d_dot[:3]
        # the reference's acceleration, from the scenario's own polynomials
        a_d = self.reference.acceleration(t_s)[:3]
        acc = a_d + self.POSITION_KP * (p_d - p) + self.POSITION_KD * (v_d - v)
        yaw, pitch, roll = euler
        f_z = self.mass * (self.g + acc[2]) / max(0.5, math.cos(pitch) * math.cos(roll))
        pitch_d = (acc[0] * math.cos(yaw) + acc[1] * math.sin(yaw)) / self.g
        roll_d = (acc[0] * math.sin(yaw) - acc[1] * math.cos(yaw)) / self.g
        pitch_d, roll_d = np.clip([pitch_d, roll_d], -self.MAX_TILT_RAD, self.MAX_TILT_RAD)
        yaw_err = (yaw_d - yaw + math.pi) % (2 * math.pi) - math.pi
        yaw_rate, pitch_rate, roll_rate = euler_rate
        mu = self.J * np.array([
            self.TILT_KP * (roll_d - roll) - self.TILT_KD * roll_rate,
            self.TILT_KP * (pitch_d - pitch) - self.TILT_KD * pitch_rate,
            self.YAW_KP * yaw_err - self.YAW_KD * yaw_rate])
        thrust = self.N_inv @ np.concatenate([[f_z], mu])

        # the arm's joints: PD about the reference, plus gravity compensation
        tau_g, _ = self._arm_gravity_and_inertia(p, euler, q)
        w, z = self.ARM_BANDWIDTH_RAD_S, self.ARM_DAMPING
        kp, kd = self.arm_inertia * w * w, self.arm_inertia * 2 * z * w
        tau = kp * (self.q_ref - q) + kd * (q_ref_rate - q_rate) + tau_g
        tau = np.clip(tau, -self.torque_limit, self.torque_limit)
        return Commands(rotor_thrust_n=thrust, joint_torque_nm=tau)

    def _ee_rotation(self, euler, q) -> np.ndarray:
        """The EE frame (DH frame 5) in the world, for the vehicle at `euler`."""
        a = self.v.arm
        R = rot_z(euler[0]) @ rot_y(euler[1]) @ rot_x(euler[2])
        roll, pitch, yaw = a.base_rpy_body_rad
        R = R @ rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
        for (_d, theta0, _a, alpha), qi in zip(a.dh, q):
            R = R @ rot_z(qi + theta0) @ rot_x(alpha)
        return R
