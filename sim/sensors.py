"""Sensor models: vehicle pose and joint positions, sampled, held, with biased Gaussian noise.

Each sample is  value + mean + std * N(0, 1)  (paper Section IV). Samples are taken on
the lockstep clock's ticks (pose every `pose_every` ticks, joints every `joint_every`)
and held in between (decision: docs/model-decisions.md). Each sensor has its own random stream,
derived from the run's seed, so that changing one sensor does not reshuffle the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadarm_iface.types import Measurements

from .plant import PlantTruth
from .vehicle import SensorParams


@dataclass(frozen=True)
class SensorConfig:
    """Rates (as divisors of the tick rate) and noise of the sensor suite."""
    pose_every: int
    joint_every: int
    noise: bool
    params: SensorParams


class SensorSuite:
    def __init__(self, config: SensorConfig, seed: int):
        self.config = config
        pose_seq, joint_seq = np.random.SeedSequence(seed).spawn(2)
        self._pose_rng = np.random.default_rng(pose_seq)
        self._joint_rng = np.random.default_rng(joint_seq)
        self._p = None
        self._euler = None
        self._q = None
        self._pose_stamp = self._joint_stamp = 0.0

    def _noisy(self, rng, value: np.ndarray, mean: float, std: float) -> np.ndarray:
        if not self.config.noise:
            return value.copy()
        return value + mean + std * rng.standard_normal(value.shape)

    def sample(self, tick: int, truth: PlantTruth) -> tuple[Measurements, bool, bool]:
        """Measurements held at `tick`; also whether the pose and the joints are new."""
        sp = self.config.params
        pose_new = tick % self.config.pose_every == 0 or self._p is None
        joint_new = tick % self.config.joint_every == 0 or self._q is None
        if pose_new:
            self._p = self._noisy(self._pose_rng, truth.p_world_m,
                                  sp.position_noise_mean_m, sp.position_noise_std_m)
            self._euler = self._noisy(self._pose_rng, truth.euler_zyx_rad,
                                      sp.attitude_noise_mean_rad, sp.attitude_noise_std_rad)
            self._pose_stamp = truth.t_s
        if joint_new:
            self._q = self._noisy(self._joint_rng, truth.q_joint_rad,
                                  sp.joint_noise_mean_rad, sp.joint_noise_std_rad)
            self._joint_stamp = truth.t_s
        meas = Measurements(truth.t_s, self._pose_stamp, self._p, self._euler,
                            self._joint_stamp, self._q)
        return meas, pose_new, joint_new
