"""A lead on the rotor setpoints against the motors' first-order lag (not in the paper,
whose rotors answer at once).

The vehicle's data sheet gives each rotor's lag 1 / (tau s + 1), tau_up while the thrust
rises and tau_down while it falls. Setting f_cmd = f + tau df/dt (the inverse, tau s + 1,
with df/dt the backward difference of the allocated thrusts over one control tick) makes
the rotors' thrust follow the allocated f instead of lagging it by tau. The led setpoints
may leave the thrust limits: the controller passes their wrench through the allocation
again (eq. 32 within the limits, its order of giving up), which returns them unchanged
when they fit.
"""

from __future__ import annotations

import numpy as np

from quadarm_sim.vehicle import RotorParams


class RotorLagLead:
    def __init__(self, rotors: RotorParams, dt_s: float):
        self.tau_up, self.tau_down = rotors.motor_time_constant_up_s, rotors.motor_time_constant_down_s
        self.dt = dt_s
        self._previous: np.ndarray | None = None

    def __call__(self, f: np.ndarray) -> np.ndarray:
        previous = f if self._previous is None else self._previous
        self._previous = f.copy()
        rate = (f - previous) / self.dt
        tau = np.where(rate > 0.0, self.tau_up, self.tau_down)
        return f + tau * rate
