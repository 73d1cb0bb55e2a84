"""Aerodynamic drag on the vehicle: body drag and rotor drag on the velocity relative to the air.

Body (body frame FLU, at the body's origin, the vehicle's CoM):
  F_body = -c (.) v_rel |v_rel|,   v_rel = v_b - R_b^T w_world      (c per body axis, N s^2/m^2)
Rotor drag and rolling moment, per rotor i, as the RotorS simulator models them
(rotors_gazebo_plugins, gazebo_motor_model.cpp): with the rotor's speed
omega_i = sqrt(|f_i| / gamma_t) (eq. 15's thrust law) and the velocity of its hub relative
to the air, less its part along the rotor axis z_b,
  v_perp,i = (I - z_b z_b^T) (v_rel + omega_b x r_i),
  F_i = -omega_i k_drag v_perp,i   (at the hub r_i),   M_i = -omega_i k_roll v_perp,i
The arm's links feel no drag (docs/scenarios.md, "Wind and drag").
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .vehicle import VehicleParams

ACROSS_THE_ROTOR = np.array([1.0, 1.0, 0.0])     # I - z_b z_b^T on a body-frame vector


class Drag:
    def __init__(self, vehicle: VehicleParams):
        a, r = vehicle.aero, vehicle.rotors
        self.c_body = np.array(a.body_drag_n_s2_m2, float)
        self.k_drag, self.k_roll = a.rotor_drag_n_s_m, a.rolling_moment_n_s
        self.gamma_t = r.thrust_coeff_n_s2
        l, h = r.arm_length_m, a.rotor_height_m
        # eq. (15)'s "+" layout: rotors on +x_b, +y_b, -x_b, -y_b
        self.hubs_body = np.array([[l, 0.0, h], [0.0, l, h], [-l, 0.0, h], [0.0, -l, h]])
        # omega_b x r_i = -[r_i]x omega_b, stacked (12 x 3); sum_i r_i x F_i = [[r_1]x ...] F
        self._hub_velocity = np.vstack([-pin.skew(r_i) for r_i in self.hubs_body])
        self._hub_moment = np.hstack([pin.skew(r_i) for r_i in self.hubs_body])

    def body_wrench(self, R_world_body: np.ndarray, v_body: np.ndarray, w_body: np.ndarray,
                    wind_world: np.ndarray, thrust_n: np.ndarray) -> np.ndarray:
        """[force; torque] in the body frame about its origin."""
        v_rel = v_body - R_world_body.T @ wind_world
        force = -self.c_body * v_rel * np.linalg.norm(v_rel)
        torque = np.zeros(3)
        if self.k_drag > 0.0 or self.k_roll > 0.0:
            omega = np.sqrt(np.abs(thrust_n) / self.gamma_t)
            v_hub = v_rel + (self._hub_velocity @ w_body).reshape(4, 3)
            omega_v_perp = omega[:, None] * (v_hub * ACROSS_THE_ROTOR)  # omega_i v_perp,i
            f_hub = -self.k_drag * omega_v_perp
            force = force + f_hub.sum(axis=0)
            torque = self._hub_moment @ f_hub.ravel() - self.k_roll * omega_v_perp.sum(axis=0)
        return np.concatenate([force, torque])
