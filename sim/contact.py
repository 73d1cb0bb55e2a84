"""What touches the vehicle: a plane the EE can press on, and wrench pulses at given times.

The surface is the plane through `point_world_m` with the unit normal `normal_world`
(pointing out of the surface, into free space). The EE point p_e is in contact when it is
behind the plane, at the penetration d = (p_0 - p_e) . n > 0. The contact force on the EE
(world) is a spring-damper along n and regularised Coulomb friction across it:

  F_n = max(0, k d - c v_n),  v_n = v_e . n          (v_n < 0: moving into the surface)
  F_t = -mu F_n v_t / sqrt(|v_t|^2 + v_eps^2),   v_t = v_e - v_n n
  F = F_n n + F_t

(v_eps = FRICTION_VELOCITY_M_S: below it friction grows linearly with the slip, so that a
held contact does not chatter between stick and slip at the plant's step). It reaches
the generalized forces through the EE's frame Jacobian: tau_ext = J_e^T F (J_e: the
linear rows, world-aligned, from Pinocchio).

A push is a wrench [force; torque] (world frame) held from at_s for duration_s on the
vehicle (at its CoM) or on the EE (at the EE point); on the EE it reaches the generalized
forces as J_e^T [F; T] with the whole 6-row Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FRICTION_VELOCITY_M_S = 0.01
PUSH_TARGETS = ("vehicle", "ee")


@dataclass(frozen=True)
class Surface:
    point_world_m: tuple[float, float, float]
    normal_world: tuple[float, float, float]        # unit
    stiffness_n_m: float
    damping_n_s_m: float = 0.0
    friction: float = 0.0                           # Coulomb coefficient mu


@dataclass(frozen=True)
class Push:
    at_s: float
    duration_s: float
    on: str                                         # PUSH_TARGETS
    force_world_n: tuple[float, float, float]
    torque_world_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def active(self, t_s: float) -> bool:
        return self.at_s <= t_s < self.at_s + self.duration_s

    @property
    def wrench_world(self) -> np.ndarray:
        return np.concatenate([self.force_world_n, self.torque_world_nm])


def penetration(surface: Surface, p_ee_world: np.ndarray) -> float:
    """d = (p_0 - p_e) . n: > 0 behind the plane (in contact)."""
    return float((np.asarray(surface.point_world_m) - p_ee_world) @ surface.normal_world)


def contact_force(surface: Surface, p_ee_world: np.ndarray, v_ee_world: np.ndarray) -> np.ndarray:
    """The contact force on the EE (world), zero out of contact."""
    d = penetration(surface, p_ee_world)
    if d <= 0.0:
        return np.zeros(3)
    n = np.asarray(surface.normal_world)
    v_n = float(v_ee_world @ n)
    f_n = max(0.0, surface.stiffness_n_m * d - surface.damping_n_s_m * v_n)
    v_t = v_ee_world - v_n * n
    f_t = -surface.friction * f_n * v_t / np.sqrt(v_t @ v_t + FRICTION_VELOCITY_M_S ** 2)
    return f_n * n + f_t
