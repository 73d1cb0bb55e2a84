"""Rotor allocation, eq. (32): f = N^-1 [f_z; mu_b], N of eq. (15)."""

from __future__ import annotations

import numpy as np

from quadarm_sim.rotors import allocation_matrix
from quadarm_sim.vehicle import RotorParams


class RotorAllocation:
    def __init__(self, rotors: RotorParams):
        self.N = allocation_matrix(rotors.arm_length_m, rotors.drag_to_thrust_m)
        self.N_inv = np.linalg.inv(self.N)

    def __call__(self, f_z: float, mu_b: np.ndarray) -> np.ndarray:
        return self.N_inv @ np.concatenate([[f_z], mu_b])
