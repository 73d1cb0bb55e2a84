"""Rotor allocation, eq. (32): f = N^-1 [f_z; mu_b], N of eq. (15), within the rotors'
thrust limits.

The paper's rotor has no limits, and there eq. (32) is all. A real rotor gives 0 .. f_max;
when N^-1 [f_z; mu_b] leaves [f_min, f_max] the wrench cannot be had whole, and the
allocation gives up, in this order:
1. yaw: f_z, mu_x, mu_y are kept exactly, and the largest fraction k in [0, 1] of mu_z
   that fits;
2. if even k = 0 does not fit, thrust: mu_x, mu_y are kept exactly and f_z moves to the
   nearest value where they fit;
3. if no f_z fits them (their spread over the rotors exceeds f_max - f_min), roll and
   pitch: mu_x, mu_y are scaled by one common factor until they just fit, f_z at the one
   value that then fits;
and after 2 or 3, as much of mu_z as still fits is added back (as in 1).
Roll and pitch keep the attitude; yaw is the slowest to matter and the cheapest to lose,
and the thrust is shifted before roll/pitch are cut, as PX4's multicopter allocation does
in its roll/pitch airmode (PX4/PX4-Autopilot, src/modules/control_allocator/
ControlAllocation/ControlAllocationSequentialDesaturation.cpp, mixAirmodeRP: the thrust
desaturates roll and pitch, then yaw is mixed in and reduced to fit).

Every step is closed form: f is affine in the quantity given up (k, f_z or the factor),
so each rotor bounds it to an interval and the rotors' intersection gives the answer.
The result is within [f_min, f_max] by construction (to rounding, far below 1e-9 N).
"""

from __future__ import annotations

import numpy as np

from quadarm_sim.rotors import allocation_matrix
from quadarm_sim.vehicle import RotorParams

# The step of the rule that shaped the last answer (RotorAllocation.last_stage).
EXACT, YAW, THRUST, ROLL_PITCH = "exact", "yaw", "thrust", "roll_pitch"


class RotorAllocation:
    """f = alloc(f_z, mu_b): eq. (32) within the thrust limits (module docstring).

    After each call:
    - `last_saturated` (4 bools): the rotors whose eq. (32) thrust N^-1 [f_z; mu_b] lay
      beyond a limit, i.e. the ones that made the allocation give part of the wrench up
      (all False when the wrench was met whole, and always on a rotor without limits);
    - `last_stage`: which step of the rule gave the answer: "exact" (N^-1 w, unchanged),
      "yaw", "thrust" or "roll_pitch" (the steps 1, 2, 3 above).
    The controller does not use them; they tell a caller (a test, a log) what was given up.
    """

    def __init__(self, rotors: RotorParams):
        self.N = allocation_matrix(rotors.arm_length_m, rotors.drag_to_thrust_m)
        self.N_inv = np.linalg.inv(self.N)
        self.has_limits = rotors.has_limits
        self.f_min, self.f_max = rotors.thrust_min_n, rotors.thrust_max_n
        self.thrust_col = self.N_inv[:, 0]       # f per newton of f_z: 1/4 on every rotor
        self.roll_pitch_cols = self.N_inv[:, 1:3]
        self.yaw_col = self.N_inv[:, 3]
        self.last_saturated = np.zeros(4, bool)
        self.last_stage = EXACT

    def __call__(self, f_z: float, mu_b: np.ndarray) -> np.ndarray:
        f = self.N_inv @ np.concatenate([[f_z], mu_b])                    # eq. (32)
        self.last_saturated = np.zeros(4, bool)
        self.last_stage = EXACT
        if not self.has_limits or self._fits(f) or not np.isfinite(f).all():
            return f
        self.last_saturated = (f < self.f_min) | (f > self.f_max)
        yaw = self.yaw_col * mu_b[2]               # each rotor's share of mu_z
        base = f - yaw                             # f_z, mu_x, mu_y with no yaw
        if self._fits(base):
            self.last_stage = YAW
        else:
            base = self._roll_pitch_at_nearest_thrust(f_z, self.roll_pitch_cols @ mu_b[:2])
        return base + self._yaw_fraction(base, yaw) * yaw

    def _fits(self, f: np.ndarray) -> bool:
        """Every rotor within the limits (False when one is NaN)."""
        return bool(f.min() >= self.f_min and f.max() <= self.f_max)

    def _yaw_fraction(self, base: np.ndarray, yaw: np.ndarray) -> float:
        """The largest k in [0, 1] with base + k yaw within the limits (base within them):
        a rotor whose yaw share raises its thrust bounds k by its headroom to f_max, one
        whose share lowers it by its headroom to f_min."""
        k = 1.0
        up, down = yaw > 0.0, yaw < 0.0
        if np.any(up):
            k = min(k, float(np.min((self.f_max - base[up]) / yaw[up])))
        if np.any(down):
            k = min(k, float(np.min((self.f_min - base[down]) / yaw[down])))
        return max(k, 0.0)

    def _roll_pitch_at_nearest_thrust(self, f_z: float, roll_pitch: np.ndarray) -> np.ndarray:
        """Steps 2 and 3: the rotors' thrusts with mu_x, mu_y (their shares `roll_pitch`),
        no yaw, and the f_z nearest the asked one that fits; when none fits, mu_x, mu_y
        scaled by one factor until the rotors' spread is f_max - f_min."""
        t = self.thrust_col[0]                 # N^-1's f_z column: the same on every rotor
        lo = (self.f_min - roll_pitch.min()) / t   # f_z range where every rotor fits
        hi = (self.f_max - roll_pitch.max()) / t
        if lo <= hi:
            self.last_stage = THRUST
            return t * min(max(f_z, lo), hi) + roll_pitch
        self.last_stage = ROLL_PITCH
        scale = (self.f_max - self.f_min) / (roll_pitch.max() - roll_pitch.min())
        roll_pitch = scale * roll_pitch
        f_z_fit = (self.f_min - roll_pitch.min()) / t   # the one f_z: lowest rotor at f_min
        return t * f_z_fit + roll_pitch
