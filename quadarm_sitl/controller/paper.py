"""The hierarchical controller of Arleo et al. (MED 2013), Section III, Fig. 2.

A controller of the contract (quadarm_iface.controller): built from the vehicle's data
sheet, the run's rates and the scenario's reference, and stepped once per control tick as
`step(t_s, measurements) -> Commands`:
  velocity estimate (first-order filter on measured positions)
  -> CLIK (16) -> position (20), (21), (23)-(27) -> attitude (28)-(31)
  -> arm (19), (33) -> rotor allocation (32).
The controller knows the airframe description (its nominal model, with the run's model
error: `inertia_scale`, `scale_gravity`) and the desired EE trajectory it is given; it
never sees the plant's state. Its gains are a profile of gains.toml.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from quadarm_iface.controller import Rates, Reference
from quadarm_iface.types import Commands, Measurements
from quadarm_sim.vehicle import VehicleParams

from quadarm_sitl.config import Gains
from .allocation import RotorAllocation
from .arm import joint_accel, joint_torque
from .attitude import body_torque, tilt_accel, torque_demand
from .clik import Clik
from .dynamics import NominalModel, mass_matrix_norms
from .filters import DirtyDerivative, LowPass
from .flatness import tilt_reference_rates
from .rotor_lag import RotorLagLead
from .position import force_demand, position_accel, thrust_and_tilt, yaw_accel


class ControllerInternals(NamedTuple):
    """What the controller computed at one tick (for logs and plots)."""
    t_s: float
    x_e_d: np.ndarray        # desired EE pose [p (world), ZYX angles]
    zeta_r: np.ndarray       # CLIK output [p_b, psi, q]
    zeta_r_dot: np.ndarray
    clik_error: np.ndarray   # e of eq. (16)
    f_z_n: float             # eq. (24)
    theta_r_rad: float       # eq. (25)
    phi_r_rad: float         # eq. (27)
    alpha: np.ndarray        # [alpha_p, alpha_psi, alpha_theta, alpha_phi, alpha_q] (11)
    M_norm: float            # Frobenius norm of the nominal M(xi) (Fig. 10)
    M0_norm: float           # ... with the 2nd and 3rd columns of M_pphi (and rows of
                             # M_pphi^T) zeroed: the terms (23) leaves out (Fig. 10)
    sigma_b_clik: np.ndarray  # the tilt [theta, phi] the CLIK (16) took (low-passed if
                              # configured): zeta_r is the EE's reference at that tilt

    def as_dict(self) -> dict:
        """By name, without t_s (the log and the telemetry carry the time): the arrays as
        they are (the log and the codec write them; nothing is converted twice a tick)."""
        return {"x_e_d": self.x_e_d, "zeta_r": self.zeta_r, "zeta_r_dot": self.zeta_r_dot,
                "clik_error": self.clik_error, "f_z_n": float(self.f_z_n),
                "theta_r_rad": float(self.theta_r_rad), "phi_r_rad": float(self.phi_r_rad),
                "alpha": self.alpha, "M_norm": float(self.M_norm),
                "M0_norm": float(self.M0_norm), "sigma_b_clik": self.sigma_b_clik}


def _filter_or_none(tau_s: float, dt_s: float, n: int):
    return DirtyDerivative(tau_s, dt_s, n) if tau_s > 0 else None


class PaperController:
    def __init__(self, vehicle: VehicleParams, rates: Rates, reference: Reference, *,
                 gains: Gains, inertia_scale: float = 1.0, scale_gravity: bool = False):
        self.gains = gains
        self.dt = rates.dt_s
        self.model = NominalModel(vehicle, inertia_scale, scale_gravity)
        self.clik = Clik(self.model, gains.clik_gain, self.dt)
        tau_v = gains.velocity_filter_tau_s
        self.pose_velocity = DirtyDerivative(tau_v, self.dt, 6, wrap=[0, 0, 0, 1, 1, 1])
        self.joint_velocity = DirtyDerivative(tau_v, self.dt, 5)
        self._pose_stamp = self._joint_stamp = None
        self._pose_rate = np.zeros(6)
        self._joint_rate = np.zeros(5)
        self.sigma_lowpass = LowPass(gains.clik_sigma_filter_tau_s, self.dt)
        self.reference_accel = _filter_or_none(gains.reference_accel_tau_s, self.dt, 9)
        self.tilt_rate_ff = _filter_or_none(gains.attitude_feedforward_tau_s, self.dt, 2)
        self.allocation = RotorAllocation(vehicle.rotors)
        self.rotor_lag_lead = (RotorLagLead(vehicle.rotors, self.dt)
                               if gains.rotor_lag_lead and vehicle.rotors.has_lag else None)
        self.trajectory = reference
        self.last: ControllerInternals | None = None    # what the last step computed
        self._started = False

    def internals(self) -> dict | None:
        """The last step's internals by name (the contract's optional part)."""
        return None if self.last is None else self.last.as_dict()

    def _estimate_rates(self, meas: Measurements) -> np.ndarray:
        """xi_dot from the first-order filter on measured positions (paper Section IV).

        Per sample: each new sample updates the filter with the time since the previous
        one and the estimate is held between samples. Per tick: the held values are
        filtered at the control rate (the 25 Hz pose then reads as a staircase).
        """
        pose = np.concatenate([meas.p_world_m, meas.euler_zyx_rad])
        if not self.gains.velocity_filter_per_sample:
            self._pose_rate = self.pose_velocity(pose)
            self._joint_rate = self.joint_velocity(meas.q_joint_rad)
        else:
            if meas.pose_stamp_s != self._pose_stamp:
                dt = None if self._pose_stamp is None else meas.pose_stamp_s - self._pose_stamp
                self._pose_rate = self.pose_velocity(pose, dt)
                self._pose_stamp = meas.pose_stamp_s
            if meas.joint_stamp_s != self._joint_stamp:
                dt = None if self._joint_stamp is None else meas.joint_stamp_s - self._joint_stamp
                self._joint_rate = self.joint_velocity(meas.q_joint_rad, dt)
                self._joint_stamp = meas.joint_stamp_s
        return np.concatenate([self._pose_rate, self._joint_rate])

    def step(self, t_s: float, meas: Measurements) -> Commands:
        g = self.gains
        xi = np.concatenate([meas.p_world_m, meas.euler_zyx_rad, meas.q_joint_rad])
        xi_dot = self._estimate_rates(meas)
        x_d, x_d_dot = self.trajectory(t_s)
        sigma_clik = self.sigma_lowpass(xi[4:6])
        if not self._started:
            self.clik.reset(np.concatenate([xi[:4], xi[6:]]), x_d, sigma_clik)
            self._started = True
        p, psi, theta, phi, q = xi[:3], xi[3], xi[4], xi[5], xi[6:]
        p_dot, psi_dot, theta_dot, phi_dot, q_dot = xi_dot[:3], xi_dot[3], xi_dot[4], xi_dot[5], xi_dot[6:]

        # Top layer: CLIK (16) on the measured sigma_b (low-passed if configured).
        zeta_r, zeta_r_dot = self.clik.step(
            x_d, x_d_dot, sigma_clik, xi_dot[4:6] if g.clik_sigma_rate else None)
        zeta_r_ddot = (self.reference_accel(zeta_r_dot) if self.reference_accel
                       else np.zeros(9))

        # Bottom layer, nominal inverse dynamics at the measured state.
        M, h = self.model.dynamics(xi, xi_dot)
        alpha_p = position_accel(g.position_kp, g.position_kv, zeta_r[:3], zeta_r_dot[:3],
                                 zeta_r_ddot[:3], p, p_dot)                      # (20)
        alpha_psi = yaw_accel(g.yaw_kp, g.yaw_kv, zeta_r[3], zeta_r_dot[3], zeta_r_ddot[3],
                              psi, psi_dot)                                       # (21)
        alpha_q = joint_accel(g.arm_kp, g.arm_kv, zeta_r[4:], zeta_r_dot[4:], zeta_r_ddot[4:],
                              q, q_dot)                                           # (19)
        # alpha = [alpha_p, alpha_psi, alpha_theta, alpha_phi, alpha_q]; the tilt
        # accelerations follow from (24)-(29) and are zero in (23)
        alpha = np.concatenate([alpha_p, [alpha_psi, 0.0, 0.0], alpha_q])
        u_f = force_demand(M, h, alpha)                                           # (23)
        f_z, theta_r, phi_r = thrust_and_tilt(u_f, psi)                           # (24)-(27)
        if g.tilt_flatness:           # Remark 2 exactly: from the reference's jerk and snap
            jerk, snap = self.trajectory.jerk_and_snap(t_s)
            m = M[0, 0]
            tr = tilt_reference_rates(u_f, m * jerk[:3], m * snap[:3], psi, zeta_r_dot[3],
                                      zeta_r_ddot[3])
            tilt_ref_rate = np.array([tr.theta_dot, tr.phi_dot])
            tilt_ref_accel = np.array([tr.theta_ddot, tr.phi_ddot])
        else:
            tilt_ref_rate = (self.tilt_rate_ff(np.array([theta_r, phi_r])) if self.tilt_rate_ff
                             else np.zeros(2))                                    # Remark 2
            tilt_ref_accel = np.zeros(2)
        alpha_theta = tilt_ref_accel[0] + tilt_accel(
            g.pitch_kp, g.pitch_kv, theta_r, tilt_ref_rate[0], theta, theta_dot)  # (28)
        alpha_phi = tilt_ref_accel[1] + tilt_accel(
            g.roll_kp, g.roll_kv, phi_r, tilt_ref_rate[1], phi, phi_dot)          # (29)
        alpha[4], alpha[5] = alpha_theta, alpha_phi
        u_mu = torque_demand(M, h, alpha)                                         # (30)
        mu_b = body_torque(u_mu, xi[3:6])                                         # (31)
        tau = joint_torque(M, h, alpha)                                           # (33)
        f = self.allocation(f_z, mu_b)                                            # (32)
        if self.rotor_lag_lead:            # the led setpoints, back within the limits
            w = self.allocation.N @ self.rotor_lag_lead(f)                        # (15)
            f = self.allocation(w[0], w[1:])                                      # (32)

        M_norm, M0_norm = mass_matrix_norms(M)                                    # Fig. 10
        self.last = ControllerInternals(
            t_s, x_d, zeta_r, zeta_r_dot, self.clik.error.copy(), f_z, theta_r, phi_r,
            alpha, M_norm, M0_norm, sigma_clik.copy())
        return Commands(rotor_thrust_n=f, joint_torque_nm=tau)
