"""Where the EE error comes from: the vehicle's pose error and the arm's, from the log.

The CLIK (16) turns the desired EE pose x_e,d into references for the vehicle (p_r and
psi_r in zeta_r) and the arm (q_r), at the tilt sigma_b it takes from the measurements
(low-passed: `sigma_b_clik`): the EE is at x_e,d (up to the CLIK's own small error e)
when the vehicle is at p_r, R_r = R(psi_r, sigma_b_clik) (eq. 1) and the joints at q_r. With the EE's offset from the vehicle in the body frame, r_b = R_b^T (p_e - p_b) as flown and r_r = R_r^T (p_e,d - p_r) as
referenced, the EE position error splits exactly (no kinematics needed, only the log):

  p_e - p_e,d = [(p_b - p_r) + (R_b - R_r) r_b]    the vehicle's pose error, carried
                                                    to the EE by the arm as flown
              + [R_r (r_b - r_r)]                  the arm's error (joints off their
                                                    reference, and what the CLIK's
                                                    compensation of the tilt misses)

and the EE rotation error R_e R_e,d^T is the vehicle's attitude error R_b R_r^T followed
by the arm's, R_be R_be,r^T (R_be = R_b^T R_e, R_be,r = R_r^T R_e,d), turned into the
world by R_b: their geodesic angles are given apiece (their sum bounds the EE's).

The vehicle's part is its pose error against the pose the CLIK solved for (position,
yaw, and the tilt the CLIK's filter has not caught up with); the arm's part is the joints'
error against q_r (the arm's loop (19)) plus the CLIK's e. It needs the controller's
internals `zeta_r` and `sigma_b_clik` (the paper's controller logs them); a log without
them has no split.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadarm_iface.frames import rotation_from_zyx

from quadarm_sitl.analysis.figure_kit import rows_with
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog

NEEDED = ("zeta_r", "sigma_b_clik")


@dataclass(frozen=True)
class EeErrorSplit:
    t_s: np.ndarray            # (n,)
    pos_total_m: np.ndarray    # (n, 3) p_e - p_e,d (world)
    pos_vehicle_m: np.ndarray  # (n, 3) the vehicle's part
    pos_arm_m: np.ndarray      # (n, 3) the arm's part
    rot_total_rad: np.ndarray  # (n,) geodesic angle of R_e R_e,d^T
    rot_vehicle_rad: np.ndarray  # (n,) of R_b R_r^T
    rot_arm_rad: np.ndarray    # (n,) of R_be R_be,r^T

    def at_peak(self) -> dict:
        """The parts at the peak of the EE position error and at the peak of its rotation
        error, with which of the two dominates there."""
        i = int(np.argmax(np.linalg.norm(self.pos_total_m, axis=1)))
        j = int(np.argmax(self.rot_total_rad))
        pv, pa = (float(np.linalg.norm(a[i])) for a in (self.pos_vehicle_m, self.pos_arm_m))
        rv, ra = float(self.rot_vehicle_rad[j]), float(self.rot_arm_rad[j])
        return {"position": {"t_s": float(self.t_s[i]),
                             "total": float(np.linalg.norm(self.pos_total_m[i])),
                             "vehicle": pv, "arm": pa,
                             "dominant": "vehicle" if pv >= pa else "arm"},
                "rotation": {"t_s": float(self.t_s[j]), "total": float(self.rot_total_rad[j]),
                             "vehicle": rv, "arm": ra,
                             "dominant": "vehicle" if rv >= ra else "arm"}}


def rotation_angle(R: np.ndarray) -> float:
    """The geodesic angle of a rotation matrix (rad, 0..pi)."""
    skew = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.arctan2(np.linalg.norm(skew), np.trace(R) - 1.0))


def ee_error_split(log: FlightLog) -> EeErrorSplit | None:
    """The split at every tick whose truth, desired EE pose and internals the log holds
    (matched on log time); None when the internals lack zeta_r or sigma_b_clik."""
    internals = {t: d for t, d in rows_with(log, T.INTERNALS, *NEEDED)}
    if not internals:
        return None
    desired = {t: d["x_e_d"] for t, d in rows_with(log, T.DESIRED_EE, "x_e_d")}
    rows = []
    for t, d in rows_with(log, T.TRUTH, "p_world_m", "euler_zyx_rad", "ee_p_world_m",
                          "ee_R_world"):
        if t not in internals or t not in desired:
            continue
        i = internals[t]
        zeta_r = np.asarray(i["zeta_r"], float)
        x_d = np.asarray(desired[t], float)
        p_b, p_e = np.asarray(d["p_world_m"], float), np.asarray(d["ee_p_world_m"], float)
        R_b = rotation_from_zyx(np.asarray(d["euler_zyx_rad"], float))
        R_e = np.asarray(d["ee_R_world"], float).reshape(3, 3)
        p_r = zeta_r[:3]
        R_r = rotation_from_zyx([zeta_r[3], *i["sigma_b_clik"]])                 # eq. (1)
        R_d = rotation_from_zyx(x_d[3:])
        r_b = R_b.T @ (p_e - p_b)
        r_r = R_r.T @ (x_d[:3] - p_r)
        rows.append((d.get("t_s", t * 1e-9), p_e - x_d[:3],
                     (p_b - p_r) + (R_b - R_r) @ r_b, R_r @ (r_b - r_r),
                     rotation_angle(R_e @ R_d.T), rotation_angle(R_b @ R_r.T),
                     rotation_angle((R_b.T @ R_e) @ (R_r.T @ R_d).T)))
    if not rows:
        return None
    cols = list(zip(*rows))
    return EeErrorSplit(*(np.array(c, dtype=float) for c in cols))
