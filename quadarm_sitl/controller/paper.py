"""The hierarchical controller of Arleo et al. (MED 2013), Section III, Fig. 2.

A controller of the contract (quadarm_iface.controller): built from the vehicle's data
sheet, the run's rates and the scenario's reference, and stepped once per control tick as
`step(t_s, measurements) -> Commands`:
  velocity estimate (first-order filter on measured positions)
  -> CLIK (16) -> position (20), (21), (23)-(27) -> attitude (28)-(31)
  -> arm (19), (33) -> rotor allocation (32).
The profile's options add, each in place of a filter (docs/gains.md, `lagfree`): the
CLIK's reference accelerations from the derivative of (16) (clik.py, eq. 16'), the tilt
references' rate and acceleration from the reference's jerk and snap (flatness.py), the
CLIK on the tilt the reference needs (`_clik_tilt`), a pose observer between the pose
samples (pose_observer.py), the translational inertia's scale adapted
(`_adapt_translation`) and integral action on position.
The controller knows the airframe description (its nominal model, with the run's model
error: `inertia_scale`, `scale_gravity`) and the desired EE trajectory it is given; it
never sees the plant's state. Its gains are a profile of gains.toml.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from quadarm_iface.controller import Rates, Reference
from quadarm_iface.frames import rotation_from_zyx
from quadarm_iface.types import Commands, Measurements
from quadarm_sim.vehicle import VehicleParams
from quadarm_sim.world_spec import Payload

from quadarm_sitl.config import Gains
from .allocation import RotorAllocation
from .arm import joint_accel, joint_torque
from .attitude import body_torque, tilt_accel, torque_demand
from .clik import Clik
from .dynamics import P, SIGMA_COLS, NominalModel, mass_matrix_norms
from .filters import DirtyDerivative, LowPass
from .flatness import tilt_reference_rates
from .planned_path import PlannedVehiclePath, planned_tilt
from .pose_observer import PoseObserver
from .rotor_lag import RotorLagLead
from .position import force_demand, position_accel, thrust_and_tilt, yaw_accel


ADAPTATION_ACCEL_M_S2 = 0.2    # a_0 of the adaptation's normalisation (_adapt_translation)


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
                 gains: Gains, inertia_scale: float = 1.0, scale_gravity: bool = False,
                 told_payload: Payload | None = None):
        """`told_payload`: a payload the scenario tells the controller of (`told = true`):
        the nominal model carries it over the scenario's plan (grasp_s to release_s): the
        controller is told the plan, not whether the grasp took."""
        self.gains = gains
        self.told_payload = told_payload
        self._carrying = False
        self.dt = rates.dt_s
        self.model = NominalModel(vehicle, inertia_scale, scale_gravity)
        self.clik = Clik(self.model, gains.clik_gain, self.dt)
        self.vehicle_path = (PlannedVehiclePath(Clik(self.model, gains.clik_gain, self.dt),
                                                reference, vehicle.gravity_m_s2)
                             if gains.tilt_flatness and gains.flatness_vehicle_path else None)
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
        self.reference = reference
        self.pose_observer = None
        if gains.pose_observer:
            sn = vehicle.sensors
            self.pose_observer = PoseObserver(
                self.dt, 1.0 / rates.pose_hz,
                sigma_z=[sn.position_noise_std_m] * 3 + [sn.attitude_noise_std_rad] * 3,
                sigma_a=[gains.observer_accel_std_m_s2] * 3
                + [gains.observer_angular_accel_std_rad_s2] * 3,
                sigma_b=[gains.observer_accel_drift_m_s3] * 3
                + [gains.observer_angular_accel_drift_rad_s3] * 3,
                wrap=[0, 0, 0, 1, 1, 1])
            self._pose_accel = np.zeros(6)
        # the scale of the translational inertia (rows p of M and C), adapted in flight
        self.translation_scale = 1.0
        self._position_integral = np.zeros(3)     # of p_r - p (gains position_ki)
        self._psi_r_rates = (0.0, 0.0)            # the last tick's psi_r_dot, psi_r_ddot
        self.g_m_s2 = vehicle.gravity_m_s2
        self.last: ControllerInternals | None = None    # what the last step computed
        self._started = False

    def internals(self) -> dict | None:
        """The last step's internals by name (the contract's optional part)."""
        return None if self.last is None else self.last.as_dict()

    def _observe(self, t_s: float, meas: Measurements, pose: np.ndarray):
        """xi and xi_dot at t_s: the pose observer's pose and rate, and the joints as
        measured, their rate through the first-order filter."""
        obs = self.pose_observer
        obs.predict(t_s, self._pose_accel)
        if meas.pose_stamp_s != self._pose_stamp:
            obs.correct(pose, meas.pose_stamp_s)
            self._pose_stamp = meas.pose_stamp_s
        q = meas.q_joint_rad
        if meas.joint_stamp_s != self._joint_stamp:
            dt = None if self._joint_stamp is None else meas.joint_stamp_s - self._joint_stamp
            self._joint_rate = self.joint_velocity(q, dt)
            self._joint_stamp = meas.joint_stamp_s
        return np.concatenate([obs.x, q]), np.concatenate([obs.v, self._joint_rate])

    def _adapt_translation(self, M, h, a_ref, p_err, p_dot_err):
        """The rows p of M and of h's C xi_dot part scaled by the estimate s of the true
        translational inertia over the nominal one, and s adapted (Slotine and Li, Int. J.
        Robotics Research 6(3), 1987, the adaptive computed torque with one parameter),
        normalised, with the EE reference's acceleration a_ref as the regressor:

          s_dot = -gamma a_ref^T (e_v + lambda e_p) / (a_0^2 + |a_ref|^2),
          e = actual - reference (zeta_r),  lambda = Kp,P / Kp,V

        The vehicle lags behind an acceleration its inertia was underrated for: e then
        points against a_ref and s grows. The regressor is the scenario's trajectory alone
        (the vehicle's own reference acceleration carries the measured tilt, whose noise
        is in e too, and drove s up); the normalisation (a_0 = ADAPTATION_ACCEL_M_S2)
        keeps the rate from growing with the square of the acceleration. In hover
        (a_ref = 0) s holds; gravity is not scaled (the nominal g(xi) is the model's)."""
        g = self.gains
        sliding = p_dot_err + (g.position_kp / g.position_kv) * p_err
        s = self.translation_scale - g.translation_adaptation_rate * self.dt * float(
            a_ref @ sliding) / (ADAPTATION_ACCEL_M_S2 ** 2 + float(a_ref @ a_ref))
        self.translation_scale = s = min(2.0, max(0.5, s))
        M_p, h_p = M.copy(), h.copy()
        grav = self.model.gravity_term
        M_p[P] *= s
        h_p[P] = s * (h[P] - grav[P]) + grav[P]
        return M_p, h_p

    def _predicted_pose_accel(self, M, h, alpha, euler_zyx_rad, f) -> np.ndarray:
        """The pose's acceleration the nominal model predicts for these commands, as the
        observer's input: the rows p of eq. (12) solved for p_ddot with the force the
        rotors give, u_f = R_b [0, 0, f_z]^T (13), (15), and the other accelerations as
        asked; the Euler angles' as asked (alpha_phi: the torque channel is fully
        actuated)."""
        f_z = float(np.sum(f))                                                    # (15)
        u_f = rotation_from_zyx(euler_zyx_rad)[:, 2] * f_z                        # (13)
        rest = M[P, 3:] @ alpha[3:]
        p_ddot = np.linalg.solve(M[P, P], u_f - h[P] - rest)                      # (12)
        return np.concatenate([p_ddot, alpha[3:6]])

    def _estimate_rates(self, t_s: float, meas: Measurements):
        """(xi, xi_dot): the measured xi and xi_dot from the first-order filter, or the
        observers' (gains `pose_observer`)."""
        xi = np.concatenate([meas.p_world_m, meas.euler_zyx_rad, meas.q_joint_rad])
        if self.pose_observer is not None:
            return self._observe(t_s, meas, xi[:6])
        return xi, self._filtered_rates(meas, xi[:6])

    def _filtered_rates(self, meas: Measurements, pose: np.ndarray) -> np.ndarray:
        """xi_dot from the first-order filter on measured positions (paper Section IV).

        Per sample: each new sample updates the filter with the time since the previous
        one and the estimate is held between samples. Per tick: the held values are
        filtered at the control rate (the 25 Hz pose then reads as a staircase).
        """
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

    def _arm_tilt_correction(self, zeta_r, zeta_r_dot, d_sigma, d_sigma_dot):
        """The joints' references moved to hold the EE where the CLIK (16) put it, against
        the tilt the CLIK did not take (the estimated tilt less the CLIK's sigma_b: what its
        filter has not passed yet): J_q dq_r = -J_sigma d_sigma (eq. 10's columns), least
        squares over the arm alone, and its rate the same with d_sigma_dot. The vehicle's
        references stay, so the correction makes no loop through the position controller
        (the CLIK's own tilt does: the EE hangs below the CoM, and the fast part of the
        measured tilt fed to (16) destabilises the cascade)."""
        J = self.clik.jacobian
        J_q_pinv, J_sigma = np.linalg.pinv(J[:, 6:]), J[:, SIGMA_COLS]
        zeta_r, zeta_r_dot = zeta_r.copy(), zeta_r_dot.copy()
        zeta_r[4:] -= J_q_pinv @ (J_sigma @ d_sigma)
        zeta_r_dot[4:] -= J_q_pinv @ (J_sigma @ d_sigma_dot)
        return zeta_r, zeta_r_dot

    def _clik_tilt(self, t_s: float, xi: np.ndarray, xi_dot: np.ndarray):
        """The tilt sigma_b the CLIK (16) takes, its rate (None: not asked for) and its
        acceleration (None: not known). The paper's: the measured sigma_b (low-passed if configured), at the
        measured rate. Planned (gains `clik_planned_tilt`): the tilt the reference needs,
        sigma_p of (25), (27) for the EE reference's acceleration and the yaw reference,
        with its rates from the reference's jerk and snap (flatness), plus the measured
        deviation from it, low-passed: the arm is asked to compensate the tilt the vehicle
        will fly, not the one it flew a filter's lag ago."""
        sigma, sigma_dot = xi[4:6], xi_dot[4:6]
        g = self.gains
        if not g.clik_planned_tilt:
            wanted = g.clik_sigma_rate or g.clik_exact_accel or g.arm_tilt_correction
            return (self.sigma_lowpass(sigma),
                    self.sigma_lowpass.rate(sigma, sigma_dot) if wanted else None, None)
        psi = xi[3] if self.clik.zeta_r is None else self.clik.zeta_r[3]
        plan, plan_dot, plan_ddot = planned_tilt(self.reference, self.g_m_s2, t_s, psi,
                                                 *self._psi_r_rates)
        deviation = self.sigma_lowpass(sigma - plan)
        deviation_dot = self.sigma_lowpass.rate(sigma - plan, sigma_dot - plan_dot)
        return plan + deviation, plan_dot + deviation_dot, plan_ddot

    def step(self, t_s: float, meas: Measurements) -> Commands:
        g = self.gains
        if self.told_payload is not None and self.told_payload.planned(t_s) != self._carrying:
            self._carrying = not self._carrying
            self.model.carry(self.told_payload if self._carrying else None)
        xi, xi_dot = self._estimate_rates(t_s, meas)
        x_d, x_d_dot = self.reference(t_s)
        sigma_clik, sigma_clik_dot, sigma_clik_ddot = self._clik_tilt(t_s, xi, xi_dot)
        if not self._started:
            self.clik.reset(np.concatenate([xi[:4], xi[6:]]), x_d, sigma_clik)
            if self.vehicle_path is not None:
                self.vehicle_path.start(np.concatenate([xi[:4], xi[6:]]), t_s)
            self._started = True
        p, psi, theta, phi, q = xi[:3], xi[3], xi[4], xi[5], xi[6:]
        p_dot, psi_dot, theta_dot, phi_dot, q_dot = xi_dot[:3], xi_dot[3], xi_dot[4], xi_dot[5], xi_dot[6:]

        # Top layer: CLIK (16) on the measured sigma_b (low-passed if configured), or on
        # the planned one; its reference accelerations exact (16'), or the output
        # differentiated through a filter (Remark 1), or none.
        exact = g.clik_exact_accel
        zeta_r, zeta_r_dot, zeta_r_ddot = self.clik.step(
            x_d, x_d_dot, sigma_clik, sigma_clik_dot if g.clik_sigma_rate else None,
            x_d_ddot=self.reference.acceleration(t_s) if exact else None,
            sigma_b_motion=sigma_clik_dot, sigma_b_accel=sigma_clik_ddot)
        if not exact:
            zeta_r_ddot = (self.reference_accel(zeta_r_dot) if self.reference_accel
                           else np.zeros(9))
        if g.clik_planned_tilt:       # the next tick's plan turns with the yaw reference
            self._psi_r_rates = (zeta_r_dot[3], zeta_r_ddot[3])
        if g.arm_tilt_correction:     # the tilt the CLIK's filter has not passed yet
            zeta_r, zeta_r_dot = self._arm_tilt_correction(
                zeta_r, zeta_r_dot, xi[4:6] - sigma_clik, xi_dot[4:6] - sigma_clik_dot)

        # Bottom layer, nominal inverse dynamics at the measured state.
        M, h = self.model.dynamics(xi, xi_dot)
        alpha_p = position_accel(g.position_kp, g.position_kv, zeta_r[:3], zeta_r_dot[:3],
                                 zeta_r_ddot[:3], p, p_dot)                      # (20)
        if g.position_ki > 0:         # (20) with integral action (not in the paper)
            self._position_integral += self.dt * (zeta_r[:3] - p)
            alpha_p = alpha_p + g.position_ki * self._position_integral
        alpha_psi = yaw_accel(g.yaw_kp, g.yaw_kv, zeta_r[3], zeta_r_dot[3], zeta_r_ddot[3],
                              psi, psi_dot)                                       # (21)
        alpha_q = joint_accel(g.arm_kp, g.arm_kv, zeta_r[4:], zeta_r_dot[4:], zeta_r_ddot[4:],
                              q, q_dot)                                           # (19)
        # alpha = [alpha_p, alpha_psi, alpha_theta, alpha_phi, alpha_q]; the tilt
        # accelerations follow from (24)-(29) and are zero in (23)
        alpha = np.concatenate([alpha_p, [alpha_psi, 0.0, 0.0], alpha_q])
        if g.translation_adaptation_rate > 0:
            M_p, h_p = self._adapt_translation(M, h, self.reference.acceleration(t_s)[:3],
                                               p - zeta_r[:3], p_dot - zeta_r_dot[:3])
        else:
            M_p, h_p = M, h
        u_f = force_demand(M_p, h_p, alpha)                                       # (23)
        f_z, theta_r, phi_r = thrust_and_tilt(u_f, psi)                           # (24)-(27)
        if g.tilt_flatness:           # Remark 2 exactly: from the reference's jerk and snap
            # u_f_dot = M_pp p_r_dddot, u_f_ddot = M_pp p_r_ddddot along the reference: the
            # vehicle's planned path's jerk and snap (planned_path.py), or the EE's
            # standing for them (gains `flatness_vehicle_path` off)
            if self.vehicle_path is not None:
                jerk, snap = self.vehicle_path.jerk_and_snap(t_s)
                self.vehicle_path.advance(t_s)            # one tick on, once a tick
            else:
                jerk, snap = (v[:3] for v in self.reference.jerk_and_snap(t_s))
            m = M_p[0, 0]
            tr = tilt_reference_rates(u_f, m * jerk, m * snap, psi, zeta_r_dot[3],
                                      zeta_r_ddot[3])
            tilt_ref_rate = (tr.theta_dot, tr.phi_dot)
            tilt_ref_accel = (tr.theta_ddot, tr.phi_ddot)
            if g.tilt_coupling:       # the terms (23) leaves out, with the tilt fed forward
                u_f = u_f + M_p[P, 4:6] @ np.array(tilt_ref_accel)
                f_z, theta_r, phi_r = thrust_and_tilt(u_f, psi)                   # (24)-(27)
        else:
            tilt_ref_rate = (self.tilt_rate_ff(np.array([theta_r, phi_r])) if self.tilt_rate_ff
                             else (0.0, 0.0))                                     # Remark 2
            tilt_ref_accel = (0.0, 0.0)
        alpha_theta = tilt_ref_accel[0] + tilt_accel(
            g.pitch_kp, g.pitch_kv, theta_r, tilt_ref_rate[0], theta, theta_dot)  # (28)
        alpha_phi = tilt_ref_accel[1] + tilt_accel(
            g.roll_kp, g.roll_kv, phi_r, tilt_ref_rate[1], phi, phi_dot)          # (29)
        alpha[4], alpha[5] = alpha_theta, alpha_phi
        u_mu = torque_demand(M, h, alpha)                                         # (30)
        mu_b = body_torque(u_mu, xi[3:6])                                         # (31)
        tau = joint_torque(M, h, alpha)                                           # (33)
        f = self.allocation(f_z, mu_b)                                            # (32)
        if self.pose_observer is not None:
            self._pose_accel = self._predicted_pose_accel(M_p, h_p, alpha, xi[3:6], f)
        if self.rotor_lag_lead:            # the led setpoints, back within the limits
            w = self.allocation.N @ self.rotor_lag_lead(f)                        # (15)
            f = self.allocation(w[0], w[1:])                                      # (32)

        M_norm, M0_norm = mass_matrix_norms(M)                                    # Fig. 10
        self.last = ControllerInternals(
            t_s, x_d, zeta_r, zeta_r_dot, self.clik.error.copy(), f_z, theta_r, phi_r,
            alpha, M_norm, M0_norm, sigma_clik)
        return Commands(rotor_thrust_n=f, joint_torque_nm=tau)
