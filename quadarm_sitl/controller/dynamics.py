"""The controller's nominal model in xi coordinates (eq. 12) and the EE kinematics.

xi = [p_b (world z-up), phi_b = [psi, theta, phi], q] and xi_dot are the coordinates and
velocities of the xi model (quadarm_sim.description.build_xi_model), so
M(xi) = crba, C(xi, xi_dot) xi_dot + g(xi) = nonLinearEffects, g(xi) = generalized gravity.
Model error (paper Section IV, decision in docs/model-decisions.md): M and C xi_dot are
`inertia_scale` times the true ones; gravity is exact unless `scale_gravity`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from quadarm_sim.description import EE_FRAME, build_xi_model
from quadarm_sim.vehicle import VehicleParams
from quadarm_sim.world import payload_inertia
from quadarm_sim.world_spec import Payload

# Column indices of xi: eta_b = [p_b, psi] and q form zeta; sigma_b = [theta, phi].
P = slice(0, 3)
PHI = slice(3, 6)
Q = slice(6, 11)
ZETA_COLS = np.array([0, 1, 2, 3, 6, 7, 8, 9, 10])
SIGMA_COLS = np.array([4, 5])


def mass_matrix_norms(M: np.ndarray) -> tuple[float, float]:
    """Frobenius norms of M(xi) and of M0 (Fig. 10): M0 is M with the theta and phi columns
    of M_pphi (and the matching rows of M_pphi^T) zeroed, the terms (23) leaves out."""
    M0 = M.copy()
    M0[P, 4:6] = 0.0
    M0[4:6, P] = 0.0
    return float(np.linalg.norm(M)), float(np.linalg.norm(M0))


def xi_from(zeta: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """xi = [p_b, psi, theta, phi, q] from zeta = [p_b, psi, q] and sigma_b = [theta, phi]."""
    return np.concatenate([zeta[:4], sigma, zeta[4:]])


class NominalModel:
    def __init__(self, params: VehicleParams, inertia_scale: float = 1.0,
                 scale_gravity: bool = False):
        self.model = build_xi_model(params)
        self.data = self.model.createData()
        self.ee_frame_id = self.model.getFrameId(EE_FRAME)
        self._upper = np.triu(np.ones((self.model.nv, self.model.nv), bool))
        self.inertia_scale = inertia_scale
        self.gravity_scale = inertia_scale if scale_gravity else 1.0
        self.gravity_term = np.zeros(self.model.nv)   # g(xi) as in the last dynamics()'s h
        frame = self.model.frames[self.ee_frame_id]
        self._ee_joint = frame.parentJoint
        self._bare_ee_inertia = self.model.inertias[self._ee_joint].copy()
        self._ee_placement = frame.placement

    def carry(self, payload: Payload | None) -> None:
        """The payload held at the EE (a scenario's `told` payload), or none: added to the
        last link's inertia as in the plant (quadarm_sim.world)."""
        self.model.inertias[self._ee_joint] = (
            self._bare_ee_inertia if payload is None
            else self._bare_ee_inertia + payload_inertia(payload, self._ee_placement))

    def dynamics(self, xi: np.ndarray, xi_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal M(xi) (11x11, symmetric) and h = C(xi, xi_dot) xi_dot + g(xi) (eq. 12)."""
        model, data = self.model, self.data
        M = pin.crba(model, data, xi)               # the upper triangle
        M = np.where(self._upper, M, M.T)
        nle = pin.nonLinearEffects(model, data, xi, xi_dot)
        g = pin.computeGeneralizedGravity(model, data, xi)
        s = self.inertia_scale
        self.gravity_term = self.gravity_scale * g
        return s * M, s * (nle - g) + self.gravity_term

    def ee_jacobian(self, xi: np.ndarray) -> np.ndarray:
        """The 6x11 Jacobian of ee_pose_jacobian alone (its own copy)."""
        return pin.computeFrameJacobian(self.model, self.data, xi, self.ee_frame_id,
                                        pin.LOCAL_WORLD_ALIGNED).copy()

    def ee_pose_jacobian(self, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """EE position (world), rotation R_e, and the 6x11 Jacobian of [p_e_dot; omega_e]
        (world frame) with respect to xi_dot: the columns of J_zeta and J_sigma (eq. 10)."""
        model, data = self.model, self.data
        J = pin.computeFrameJacobian(model, data, xi, self.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
        oMf = pin.updateFramePlacement(model, data, self.ee_frame_id)
        return oMf.translation.copy(), oMf.rotation.copy(), J
