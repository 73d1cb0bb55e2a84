"""Frame conventions shared by the plant, the controller and the wire.

- world: z up (ENU-like: x, y horizontal, z up), the paper's frame;
- body: x forward, z along the thrust (the paper's Sigma_b; FLU);
- attitude: ZYX Euler angles phi_b = [psi, theta, phi] (yaw, pitch, roll),
  R_b = Rz(psi) Ry(theta) Rx(phi) (eq. 1).
"""

from __future__ import annotations

import math

import numpy as np


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_zyx(euler_zyx_rad) -> np.ndarray:
    """eq. (1): R = Rz(psi) Ry(theta) Rx(phi), euler_zyx_rad = [psi, theta, phi]."""
    psi, theta, phi = euler_zyx_rad
    return rot_z(psi) @ rot_y(theta) @ rot_x(phi)


def zyx_from_rotation(R: np.ndarray) -> np.ndarray:
    """Inverse of eq. (1): [psi, theta, phi] with theta in [-pi/2, pi/2]."""
    psi = math.atan2(R[1, 0], R[0, 0])
    theta = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    phi = math.atan2(R[2, 1], R[2, 2])
    return np.array([psi, theta, phi])


def euler_rate_map(euler_zyx_rad) -> np.ndarray:
    """T(phi_b) of eq. (9): omega_world = T(phi_b) d/dt [psi, theta, phi]."""
    psi, theta, _phi = euler_zyx_rad
    cps, sps = math.cos(psi), math.sin(psi)
    cth, sth = math.cos(theta), math.sin(theta)
    return np.array([[0.0, -sps, cps * cth],
                     [0.0, cps, sps * cth],
                     [1.0, 0.0, -sth]])


def euler_rate_map_dot(euler_zyx_rad, euler_rate) -> np.ndarray:
    """d/dt T(phi_b) of eq. (9) when the angles move at euler_rate = d/dt [psi, theta, phi]."""
    psi, theta, _phi = euler_zyx_rad
    dpsi, dtheta, _dphi = euler_rate
    cps, sps = math.cos(psi), math.sin(psi)
    cth, sth = math.cos(theta), math.sin(theta)
    return np.array([[0.0, -cps * dpsi, -sps * cth * dpsi - cps * sth * dtheta],
                     [0.0, -sps * dpsi, cps * cth * dpsi - sps * sth * dtheta],
                     [0.0, 0.0, -cth * dtheta]])


def body_rate_map(euler_zyx_rad) -> np.ndarray:
    """Q(theta, phi) = R_b^T T(phi_b): omega_body = Q d/dt [psi, theta, phi] (it does not
    depend on psi)."""
    _psi, theta, phi = euler_zyx_rad
    cth, sth = math.cos(theta), math.sin(theta)
    cph, sph = math.cos(phi), math.sin(phi)
    return np.array([[-sth, 0.0, 1.0],
                     [sph * cth, cph, 0.0],
                     [cph * cth, -sph, 0.0]])


def wrap_angle(a):
    """Wrap to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi
