"""A pose observer: the vehicle's pose and its rate at every control tick, from 25 Hz samples.

The paper estimates xi_dot with a first-order filter on the measured positions (Section
IV). Between two 25 Hz pose samples that estimate holds the last sample, and its rate
lags by the filter's time constant and half a sample: at the helix's 1.4 m/s the held
position alone is up to 56 mm behind. The observer predicts instead, at the control rate,
per coordinate of the pose (p_b world z-up, and the ZYX angles [psi, theta, phi] of xi),
with the acceleration a that the controller's last commands give through its nominal
model (PaperController._predicted_pose_accel), and the part b of it the prediction gets
wrong (model error: the nominal M is 0.9 times the true one in paper conditions; a
biased attitude sample tilts the predicted thrust; the arm's reaction), a slow drift:

  x <- x + v dt + (a + b) dt^2 / 2,  v <- v + (a + b) dt,  b <- b           (prediction)

and corrects at every new sample z, against the prediction for the sample's stamp:

  nu = z - x(stamp),  [x, v, b] <- [x, v, b] + K nu                         (correction)

K is the steady-state gain of the Kalman filter of that model over one sample period T:
measurement noise sigma_z (the sensor's, from the vehicle's data sheet), white
acceleration noise sigma_a and a random walk of b of intensity sigma_b (gains of the
profile), from the discrete Riccati equation iterated to its fixed point (with sigma_b = 0
it is the alpha-beta filter of the continuous white-noise acceleration model: Bar-Shalom,
Li and Kirubarajan, Estimation with Applications to Tracking and Navigation, 2001,
sec. 6.5). b only corrects the
prediction; the controller does not act on it. Angle residuals are wrapped.

The first samples take the gains the same filter has on its way to that steady state,
started from a body at rest (start_gains; every flight starts at rest in hover): the first
sample z_0 is the pose, v = 0 and b = 0, and the first samples are averaged. The
steady-state gain from the first sample on would hold z_0's noise (5 mm) as if it were
the pose and read its decay as motion, and the vehicle would fly that noise.
"""

from __future__ import annotations

import numpy as np

from quadarm_iface.frames import wrap_angle


def _model(T: float, sigma_a: float, sigma_b: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of [x, v, b] over one sample period T: white acceleration noise of
    intensity sigma_a, b a random walk of intensity sigma_b."""
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    Qa = sigma_a ** 2 * np.array([[T ** 3 / 3, T ** 2 / 2, 0.0], [T ** 2 / 2, T, 0.0],
                                  [0.0, 0.0, 0.0]])
    Qb = sigma_b ** 2 * np.array([[T ** 5 / 20, T ** 4 / 8, T ** 3 / 6],
                                  [T ** 4 / 8, T ** 3 / 3, T ** 2 / 2],
                                  [T ** 3 / 6, T ** 2 / 2, T]])
    return F, Qa + Qb


def _riccati_step(F, Q, R, P) -> tuple[np.ndarray, np.ndarray]:
    """One sample of the Kalman filter's covariance: the gain K and the posterior P."""
    P_prior = F @ P @ F.T + Q
    K = P_prior[:, 0] / (P_prior[0, 0] + R)
    return K, P_prior - np.outer(K, P_prior[0, :])


def steady_state_gain(T: float, sigma_z: float, sigma_a: float, sigma_b: float,
                      iterations: int = 2000) -> np.ndarray:
    """The Kalman gain K (3) of [x, v, b] sampled every T: white acceleration noise of
    intensity sigma_a, b a random walk of intensity sigma_b, measurement noise sigma_z."""
    F, Q = _model(T, sigma_a, sigma_b)
    P = np.diag([1.0, 1.0, 1.0 if sigma_b > 0 else 0.0])   # sigma_b = 0: no drift, b = 0
    for _ in range(iterations):
        K, P = _riccati_step(F, Q, sigma_z ** 2, P)
    return K


def start_gains(T: float, sigma_z: float, sigma_a: float, sigma_b: float,
                rtol: float = 1e-3) -> np.ndarray:
    """The Kalman gains (k, 3) of the samples after the first, until they are within rtol
    of the steady state, for a body at rest when the first sample z_0 comes: the filter
    started at x = z_0 (P_x = sigma_z^2), v = 0 and b = 0 (known: every flight starts at
    rest in hover). The first samples are then weighed as what they are, one noisy sample
    among few (the position's gain starts at 1/2 and falls: the first samples are
    averaged), where the steady-state gain would hold the first sample's noise for the
    filter's whole time constant and read it as motion."""
    F, Q = _model(T, sigma_a, sigma_b)
    K_ss = steady_state_gain(T, sigma_z, sigma_a, sigma_b)
    P = np.diag([sigma_z ** 2, 0.0, 0.0])
    gains = []
    for _ in range(2000):
        K, P = _riccati_step(F, Q, sigma_z ** 2, P)
        gains.append(K)
        if np.all(np.abs(K - K_ss) <= rtol * np.abs(K_ss) + 1e-12):
            break
    return np.array(gains)


class PoseObserver:
    def __init__(self, dt_s: float, sample_period_s: float, sigma_z, sigma_a, sigma_b,
                 wrap):
        """The samples after the first take the Kalman filter's gains from a body at rest
        (start_gains), then the steady-state gain K."""
        self.dt = dt_s
        self.K = np.array([steady_state_gain(sample_period_s, z, a, b)
                           for z, a, b in zip(sigma_z, sigma_a, sigma_b)])   # (n, 3)
        per_coord = [start_gains(sample_period_s, z, a, b)
                     for z, a, b in zip(sigma_z, sigma_a, sigma_b)]
        k = max(len(g) for g in per_coord)
        self._start_K = np.stack(                      # (k, n, 3): the k samples after z_0,
            [np.vstack([g, np.repeat(K[None], k - len(g), 0)])   # each padded with K
             for g, K in zip(per_coord, self.K)], axis=1)
        self._corrections = 0
        self.wrap = np.asarray(wrap, bool)
        n = len(self.wrap)
        self.x = None
        self.v = np.zeros(n)
        self.b = np.zeros(n)
        self.t_s = None
        self._history: dict[float, np.ndarray] = {}   # predicted x by tick time

    def predict(self, t_s: float, a: np.ndarray) -> None:
        """Advance to t_s (one control tick) with the acceleration a, held over it."""
        if self.x is None:
            return
        dt = self.dt if self.t_s is None else t_s - self.t_s
        acc = np.asarray(a) + self.b
        self.x = self.x + self.v * dt + 0.5 * acc * dt * dt
        self.v = self.v + acc * dt
        self.t_s = t_s
        self._history[round(t_s, 9)] = self.x
        if len(self._history) > 256:               # a second of ticks is plenty of age
            self._history.pop(next(iter(self._history)))

    def correct(self, z: np.ndarray, stamp_s: float) -> None:
        """A new sample z taken at stamp_s: the residual against the prediction for that
        time (a late sample is compared with where the vehicle was then)."""
        z = np.asarray(z, float)
        if self.x is None:
            self.x, self.t_s = z.copy(), stamp_s
            self._history[round(stamp_s, 9)] = self.x
            return
        nu = z - self._history.get(round(stamp_s, 9), self.x)
        nu[self.wrap] = wrap_angle(nu[self.wrap])
        K = (self._start_K[self._corrections] if self._corrections < len(self._start_K)
             else self.K)
        self._corrections += 1
        self.x = self.x + K[:, 0] * nu
        self.v = self.v + K[:, 1] * nu
        self.b = self.b + K[:, 2] * nu
        if self.wrap.any():
            self.x[self.wrap] = wrap_angle(self.x[self.wrap])
        self._history.clear()                       # later samples: against the new state
