"""The wind at the vehicle: a mean vector that may step or ramp at given times, plus gusts
from the Dryden turbulence model, in the world frame (z-up), m/s.

Dryden (MIL-F-8785C; the form of MATLAB's "Dryden Wind Turbulence Model (Continuous)"):
each gust component is white noise through a shaping filter whose spectrum has the
component's intensity sigma (m/s, its standard deviation) and length scale L (m), swept
past the vehicle at the speed V (Taylor's frozen field):

  H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)                   (longitudinal)
  H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2
  H_w(s) = sigma_w sqrt(L_w / (pi V)) (1 + sqrt(3) (L_w / V) s) / (1 + (L_w / V) s)^2

driven by white noise of intensity pi, so that each output's variance is sigma^2 (tested).
u is along the mean wind's horizontal direction (world x when there is none), v across
it (horizontal), w vertical. The filters are discretised once (zero-order hold over the
plant's step); each step draws one normal sample per component from the run's own stream.
The wind is a point model: the same at the vehicle's body and rotors, held over a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WindChange:
    """From at_s the mean wind goes to to_world_m_s, linearly over ramp_s (0: a step)."""
    at_s: float
    to_world_m_s: tuple[float, float, float]
    ramp_s: float = 0.0


@dataclass(frozen=True)
class DrydenGusts:
    intensity_m_s: tuple[float, float, float]     # sigma_u, sigma_v, sigma_w
    length_scale_m: tuple[float, float, float]    # L_u, L_v, L_w
    speed_m_s: float                              # V of the filters


@dataclass(frozen=True)
class WindParams:
    mean_world_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    changes: tuple[WindChange, ...] = ()
    gusts: DrydenGusts | None = None
    drag: bool = True                     # the vehicle feels it (sim.aero); False: logged only


def mean_wind(params: WindParams, t_s: float) -> np.ndarray:
    """The mean wind at t_s (world), the steps and ramps applied in order."""
    w = np.array(params.mean_world_m_s, float)
    for ch in params.changes:
        if t_s < ch.at_s:
            break
        to = np.array(ch.to_world_m_s, float)
        frac = 1.0 if ch.ramp_s <= 0.0 else min(1.0, (t_s - ch.at_s) / ch.ramp_s)
        w = w + frac * (to - w)
    return w


def dryden_filters(g: DrydenGusts) -> list[tuple[np.ndarray, np.ndarray]]:
    """(numerator, denominator) in s of H_u, H_v, H_w."""
    (su, sv, sw), (Lu, Lv, Lw), V = g.intensity_m_s, g.length_scale_m, g.speed_m_s
    out = [(np.array([su * math.sqrt(2.0 * Lu / (math.pi * V))]), np.array([Lu / V, 1.0]))]
    for sigma, L in ((sv, Lv), (sw, Lw)):
        T = L / V
        gain = sigma * math.sqrt(L / (math.pi * V))
        out.append((gain * np.array([math.sqrt(3.0) * T, 1.0]),
                    np.array([T * T, 2.0 * T, 1.0])))
    return out


NOISE_INTENSITY = math.pi     # of the white noise driving the filters: output variance sigma^2


def discrete_gust_filter(g: DrydenGusts, dt_s: float):
    """(A, B, C, D) of the three filters side by side, zero-order hold over dt_s: the
    state x advances x <- A x + B e and the gust [u, v, w] is C x + D e."""
    from scipy import linalg, signal        # only a flight with gusts pays for the import
    parts = []
    for num, den in dryden_filters(g):
        A, B, C, D = signal.tf2ss(num, den)
        parts.append(signal.cont2discrete((A, B, C, D), dt_s, method="zoh")[:4])
    return tuple(linalg.block_diag(*(p[i] for p in parts)) for i in range(4))


class Wind:
    """The wind field of a run; `step()` once per plant step gives the wind over it."""

    def __init__(self, params: WindParams, dt_s: float, rng: np.random.Generator):
        self.params = params
        self.dt = dt_s
        self.rng = rng
        self._noise_std = math.sqrt(NOISE_INTENSITY / dt_s)   # white noise held over dt
        self._filter = None
        if params.gusts is not None and any(s > 0 for s in params.gusts.intensity_m_s):
            self._filter = discrete_gust_filter(params.gusts, dt_s)
            self._x = np.zeros(self._filter[0].shape[0])
        self.gust_world_m_s = np.zeros(3)

    @staticmethod
    def gust_axes(mean: np.ndarray) -> np.ndarray:
        """Columns u (along the mean wind, horizontal), v (across it), w (up), world."""
        n = math.hypot(mean[0], mean[1])
        ux, uy = (mean[0] / n, mean[1] / n) if n > 1e-9 else (1.0, 0.0)
        return np.array([[ux, -uy, 0.0], [uy, ux, 0.0], [0.0, 0.0, 1.0]])   # v = z x u

    def step(self, t_s: float) -> np.ndarray:
        """The wind (world) over the plant step starting at t_s; advances the gusts."""
        mean = mean_wind(self.params, t_s)
        if self._filter is None:
            return mean
        A, B, C, D = self._filter
        e = self._noise_std * self.rng.standard_normal(3)
        gust_uvw = C @ self._x + D @ e
        self._x = A @ self._x + B @ e
        self.gust_world_m_s = self.gust_axes(mean) @ gust_uvw
        return mean + self.gust_world_m_s
