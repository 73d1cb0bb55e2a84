"""Discrete first-order filters at a fixed step (backward Euler)."""

from __future__ import annotations

import numpy as np


class LowPass:
    """y' = (x - y) / tau. tau = 0 passes x through."""

    def __init__(self, tau_s: float, dt_s: float):
        self.tau = tau_s
        self.a = 0.0 if tau_s <= 0 else tau_s / (tau_s + dt_s)
        self.y = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        self.y = x.copy() if self.y is None else self.a * self.y + (1.0 - self.a) * x
        return self.y

    def rate(self, x: np.ndarray, x_dot: np.ndarray) -> np.ndarray:
        """dy/dt = (x - y) / tau after the last call; x_dot itself when tau = 0."""
        if self.tau <= 0 or self.y is None:
            return np.asarray(x_dot, float)
        return (np.asarray(x, float) - self.y) / self.tau


class DirtyDerivative:
    """s / (tau s + 1) applied to x: the velocity estimate from measured positions.

    tau dv/dt + v = dx/dt, discretised: v_k = (tau v_{k-1} + x_k - x_{k-1}) / (tau + dt).
    `wrap` marks entries that are angles (their differences are wrapped to [-pi, pi)).
    """

    def __init__(self, tau_s: float, dt_s: float, n: int, wrap: np.ndarray | None = None):
        self.tau, self.dt = tau_s, dt_s
        self.v = np.zeros(n)
        self.x_prev = None
        self.wrap = np.zeros(n, bool) if wrap is None else np.asarray(wrap, bool)
        self._any_wrap = bool(self.wrap.any())

    def __call__(self, x: np.ndarray, dt_s: float | None = None) -> np.ndarray:
        """Update with sample x taken dt_s after the previous one (default: the fixed step)."""
        x = np.asarray(x, float)
        if self.x_prev is None:
            self.x_prev = x.copy()
            return self.v
        dx = x - self.x_prev
        if self._any_wrap:
            dx[self.wrap] = (dx[self.wrap] + np.pi) % (2 * np.pi) - np.pi
        self.v = (self.tau * self.v + dx) / (self.tau + (self.dt if dt_s is None else dt_s))
        self.x_prev = x.copy()
        return self.v
