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
"""

from __future__ import annotations

import numpy as np

from quadarm_iface.frames import wrap_angle


def steady_state_gain(T: float, sigma_z: float, sigma_a: float, sigma_b: float,
                      iterations: int = 2000) -> np.ndarray:
    """The Kalman gain K (3) of [x, v, b] sampled every T: white acceleration noise of
    intensity sigma_a, b a random walk of intensity sigma_b, measurement noise sigma_z."""
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    Qa = sigma_a ** 2 * np.array([[T ** 3 / 3, T ** 2 / 2, 0.0], [T ** 2 / 2, T, 0.0],
                                  [0.0, 0.0, 0.0]])
    Qb = sigma_b ** 2 * np.array([[T ** 5 / 20, T ** 4 / 8, T ** 3 / 6],
                                  [T ** 4 / 8, T ** 3 / 3, T ** 2 / 2],
                                  [T ** 3 / 6, T ** 2 / 2, T]])
    Q, R = Qa + Qb, sigma_z ** 2
    P = np.diag([1.0, 1.0, 1.0 if sigma_b > 0 else 0.0])   # sigma_b = 0: no drift, b = 0
    for _ in range(iterations):
        P_prior = F @ P @ F.T + Q
        K = P_prior[:, 0] / (P_prior[0, 0] + R)
        P = P_prior - np.outer(K, P_prior[0, :])
    return K


class PoseObserver:
    def __init__(self, dt_s: float, sample_period_s: float, sigma_z, sigma_a, sigma_b,
                 wrap):
        self.dt = dt_s
        self.K = np.array([steady_state_gain(sample_period_s, z, a, b)
                           for z, a, b in zip(sigma_z, sigma_a, sigma_b)])   # (n, 3)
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
        self.x = self.x + self.K[:, 0] * nu
        self.v = self.v + self.K[:, 1] * nu
        self.b = self.b + self.K[:, 2] * nu
        if self.wrap.any():
            self.x[self.wrap] = wrap_angle(self.x[self.wrap])
        self._history.clear()                       # later samples: against the new state
