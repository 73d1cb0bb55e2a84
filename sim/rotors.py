"""Rotors: allocation matrix N of eq. (15) and the rotor (motor) model.

Rotor numbering from eq. (15): 1 on +x_b, 2 on +y_b, 3 on -x_b, 4 on -y_b ("+" layout);
rotors 1 and 3 give +c yaw torque per newton, 2 and 4 give -c.
"""

from __future__ import annotations

import math

import numpy as np

from .vehicle import RotorParams


def allocation_matrix(arm_length_m: float, drag_to_thrust_m: float) -> np.ndarray:
    """eq. (15): [f_z; mu_b] = N f, mu_b the body (x, y, z) torque."""
    l, c = arm_length_m, drag_to_thrust_m
    return np.array([[1.0, 1.0, 1.0, 1.0],
                     [0.0, l, 0.0, -l],
                     [-l, 0.0, l, 0.0],
                     [c, -c, c, -c]])


class RotorModel:
    """Thrust per rotor: ideal (f = f_cmd) or first-order lag, clipped to the limits."""

    def __init__(self, params: RotorParams):
        self.params = params
        self.N = allocation_matrix(params.arm_length_m, params.drag_to_thrust_m)
        self.thrust_n = np.zeros(4)

    def reset(self, thrust_n: np.ndarray) -> None:
        self.thrust_n = np.clip(np.asarray(thrust_n, float), self.params.thrust_min_n,
                                self.params.thrust_max_n)

    def advance(self, command_n: np.ndarray, dt_s: float) -> np.ndarray:
        """Hold `command_n` for dt_s; return the thrust to apply over that interval."""
        target = np.clip(command_n, self.params.thrust_min_n, self.params.thrust_max_n)
        tau = self.params.motor_time_constant_s
        if tau <= 0.0:
            self.thrust_n = target
        else:
            self.thrust_n = target + (self.thrust_n - target) * math.exp(-dt_s / tau)
        return self.thrust_n

    def wrench(self, thrust_n: np.ndarray) -> np.ndarray:
        """eq. (15): [f_z; mu_b] = N f (f_z along z_b, mu_b the body torque)."""
        return self.N @ thrust_n
