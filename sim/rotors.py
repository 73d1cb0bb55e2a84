"""Rotors: allocation matrix N of eq. (15), the rotor (motor) model, saturation.

Rotor numbering from eq. (15): 1 on +x_b, 2 on +y_b, 3 on -x_b, 4 on -y_b ("+" layout);
rotors 1 and 3 give +c yaw torque per newton, 2 and 4 give -c.

No Pinocchio here: the analysis imports `saturated` without the plant.
"""

from __future__ import annotations

import math

import numpy as np

from .vehicle import NO_LIMIT_N, RotorParams

# A command within this of a thrust limit counts as at the limit (saturated).
SATURATION_TOLERANCE_N = 1e-6


def allocation_matrix(arm_length_m: float, drag_to_thrust_m: float) -> np.ndarray:
    """eq. (15): [f_z; mu_b] = N f, mu_b the body (x, y, z) torque."""
    l, c = arm_length_m, drag_to_thrust_m
    return np.array([[1.0, 1.0, 1.0, 1.0],
                     [0.0, l, 0.0, -l],
                     [-l, 0.0, l, 0.0],
                     [c, -c, c, -c]])


def saturated(command_n, rotors: RotorParams) -> np.ndarray:
    """Per rotor: whether the thrust command is at or beyond a limit of the vehicle's
    rotors (`saturated_between` their two limits; all False without limits)."""
    return saturated_between(command_n, rotors.thrust_min_n, rotors.thrust_max_n)


def saturated_between(command_n, f_min: float, f_max: float) -> np.ndarray:
    """The rule from the two limit numbers (what a flight log holds): per rotor, the
    command at or beyond a limit within SATURATION_TOLERANCE_N; a limit of magnitude
    NO_LIMIT_N or more is none; NaN is not saturated."""
    f = np.asarray(command_n, float)
    out = np.zeros(f.shape, bool)
    if abs(f_min) < NO_LIMIT_N:
        out |= f <= f_min + SATURATION_TOLERANCE_N
    if abs(f_max) < NO_LIMIT_N:
        out |= f >= f_max - SATURATION_TOLERANCE_N
    return out


class RotorModel:
    """Thrust per rotor: ideal (f = f_cmd) or a first-order lag towards the command.
    The commands come saturated to the vehicle's limits (the failsafe's, the one place they
    act). The lag's time constant is `motor_time_constant_up_s` while the command is above
    the rotor's thrust, `motor_time_constant_down_s` otherwise;
    each is discretised exactly over a step: f <- f_cmd + (f - f_cmd) exp(-dt / tau)
    (tau = 0: f <- f_cmd)."""

    def __init__(self, params: RotorParams):
        self.params = params
        self.N = allocation_matrix(params.arm_length_m, params.drag_to_thrust_m)
        self.thrust_n = np.zeros(4)

    def reset(self, thrust_n: np.ndarray) -> None:
        self.thrust_n = np.asarray(thrust_n, float).copy()

    def over_step(self, command_n: np.ndarray, dt_s: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hold `command_n` for dt_s: the thrust at the start, the middle and the end of the
        interval (the exact first-order response, for the plant's RK4 stages), and advance
        to the end. The lag's constant per rotor holds for the whole interval: the thrust
        approaches the command monotonically, so it never crosses it."""
        p = self.params
        target = np.asarray(command_n, float)
        start = self.thrust_n
        if not p.has_lag:
            self.thrust_n = target
            return target, target, target
        up = target > start
        gap = start - target
        mid = target + gap * np.where(up, _decay(dt_s / 2, p.motor_time_constant_up_s),
                                      _decay(dt_s / 2, p.motor_time_constant_down_s))
        end = target + gap * np.where(up, _decay(dt_s, p.motor_time_constant_up_s),
                                      _decay(dt_s, p.motor_time_constant_down_s))
        self.thrust_n = end
        return start, mid, end

    def wrench(self, thrust_n: np.ndarray) -> np.ndarray:
        """eq. (15): [f_z; mu_b] = N f (f_z along z_b, mu_b the body torque)."""
        return self.N @ thrust_n


def _decay(dt_s: float, tau_s: float) -> float:
    """exp(-dt / tau) of the exact first-order step; 0 (the command at once) for tau = 0."""
    return math.exp(-dt_s / tau_s) if tau_s > 0.0 else 0.0
