"""Flight metrics and the summary JSON (a contract: later tools read it).

EE errors are ground truth against the scenario's desired trajectory: position error is
||p_e,d - p_e||, orientation error is the norm of the difference of the ZYX angles
(paper Fig. 7b). "final" values are means over the last `final_window_s` of the run.
*Stable*: no divergence limit crossed; *settled*: stable, and the final EE errors within
the run's `[settled]` band (a sustained oscillation is stable, not settled).

Rotor saturation: given the vehicle's rotors (`rotors`, and the control tick `tick_s`),
`rotor_saturated_s` is, per rotor, the time during which the command that reaches the
plant was at or beyond a thrust limit (`quadarm_sim.rotors.saturated`), one tick for
each such command; `rotor_limits_n` is [thrust_min_n, thrust_max_n], null for a rotor
without limits (the paper's). Without `rotors` the summary has neither key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from quadarm_iface.frames import wrap_angle
from quadarm_sim.rotors import saturated
from quadarm_iface.types import Commands

from quadarm_sitl.config import Divergence, SettledBand

if TYPE_CHECKING:              # the analysis reads logs with these metrics: no Pinocchio there
    from quadarm_sim.plant import PlantTruth
    from quadarm_sim.vehicle import RotorParams

FINAL_WINDOW_S = 5.0


class DivergenceKind(str, Enum):
    """Why a run ended early (the summary's `divergence_kind`; `divergence_reason` says it
    with the measured value and the limit)."""
    NONFINITE = "nonfinite"            # a non-finite state or command (NaN / inf)
    EE_POSITION = "ee_position"        # EE position error past [divergence] ee_pos_err_m
    EE_ORIENTATION = "ee_orientation"  # EE orientation error past ee_rot_err_rad
    TILT = "tilt"                      # the vehicle's |pitch| or |roll| past tilt_rad
    SPEED = "speed"                    # the vehicle's speed past speed_m_s
    FAILSAFE = "failsafe"              # the failsafe ended it (stale, lost or failed controller)


@dataclass
class FlightMetrics:
    divergence: Divergence
    settled_band: SettledBand = SettledBand()   # final errors of a settled flight
    rotors: RotorParams | None = None      # the vehicle's: for rotor_saturated_s
    tick_s: float = 0.0                    # the control tick: time per saturated command
    t_s: list = field(default_factory=list)
    ee_pos_err_m: list = field(default_factory=list)
    ee_rot_err_rad: list = field(default_factory=list)
    ik_pos_err_m: list = field(default_factory=list)
    ik_rot_err_rad: list = field(default_factory=list)
    rotor_min_n: float = math.inf
    rotor_max_n: float = -math.inf
    joint_torque_max_nm: np.ndarray = field(default_factory=lambda: np.zeros(5))
    rotor_saturated_s: np.ndarray = field(default_factory=lambda: np.zeros(4))
    ee_trace: list = field(default_factory=list)   # (t, p_e (3), phi_e (3)) per tick
    vehicle_trace: list = field(default_factory=list)  # (t, p_b (3), phi_b (3)) per tick
    diverged_at_s: float | None = None
    divergence_reason: str | None = None
    divergence_kind: DivergenceKind | None = None

    def record(self, truth: PlantTruth, x_e_d: np.ndarray, clik_error: np.ndarray | None,
               commands: Commands) -> bool:
        """Record one tick; return False (and keep the reason) when the run diverges."""
        ee_euler = truth.ee_euler_zyx_rad
        pos_err = math.dist(x_e_d[:3], truth.ee_p_world_m)
        rot_err = math.hypot(*wrap_angle(x_e_d[3:] - ee_euler))
        self.ee_trace.append((truth.t_s, truth.ee_p_world_m, ee_euler))
        self.vehicle_trace.append((truth.t_s, truth.p_world_m, truth.euler_zyx_rad))
        self.t_s.append(truth.t_s)
        self.ee_pos_err_m.append(pos_err)
        self.ee_rot_err_rad.append(rot_err)
        if clik_error is not None:
            self.ik_pos_err_m.append(math.hypot(*clik_error[:3]))
            self.ik_rot_err_rad.append(math.hypot(*clik_error[3:]))
        f = commands.rotor_thrust_n
        if np.isfinite(f).all():
            self.rotor_min_n = min(self.rotor_min_n, float(f.min()))
            self.rotor_max_n = max(self.rotor_max_n, float(f.max()))
        tau = np.abs(commands.joint_torque_nm)
        if np.isfinite(tau).all():
            self.joint_torque_max_nm = np.maximum(self.joint_torque_max_nm, tau)
        diverged = self._divergence(truth, pos_err, rot_err, commands)
        if diverged:
            self.diverged_at_s = truth.t_s
            self.divergence_kind, self.divergence_reason = diverged
            return False
        if self.rotors is not None and self.rotors.has_limits:   # the command flies this tick
            at_limit = saturated(f, self.rotors)
            if at_limit.any():             # (adding zeros changes no bit: skipped)
                self.rotor_saturated_s += self.tick_s * at_limit
        return True

    def failsafe_ended(self, at_s: float, reason: str) -> None:
        """The failsafe ended the run (no divergence limit crossed before)."""
        if self.diverged_at_s is None:
            self.diverged_at_s, self.divergence_kind = at_s, DivergenceKind.FAILSAFE
            self.divergence_reason = "failsafe: " + reason

    def _divergence(self, truth: PlantTruth, pos_err: float, rot_err: float,
                    commands: Commands) -> tuple[DivergenceKind, str] | None:
        d, kind = self.divergence, DivergenceKind
        state = np.concatenate([truth.p_world_m, truth.euler_zyx_rad, truth.v_world_m_s,
                                truth.q_joint_rad, commands.rotor_thrust_n,
                                commands.joint_torque_nm])
        if not np.isfinite(state).all():
            return kind.NONFINITE, "non-finite state or command (NaN/inf)"
        if pos_err > d.ee_pos_err_m:
            return kind.EE_POSITION, f"EE position error {pos_err:.3f} m > {d.ee_pos_err_m} m"
        if rot_err > d.ee_rot_err_rad:
            return (kind.EE_ORIENTATION,
                    f"EE orientation error {rot_err:.3f} rad > {d.ee_rot_err_rad} rad")
        tilt = max(abs(truth.euler_zyx_rad[1]), abs(truth.euler_zyx_rad[2]))
        if tilt > d.tilt_rad:
            return kind.TILT, f"vehicle tilt {tilt:.3f} rad > {d.tilt_rad} rad"
        speed = math.hypot(*truth.v_world_m_s)
        if speed > d.speed_m_s:
            return kind.SPEED, f"vehicle speed {speed:.2f} m/s > {d.speed_m_s} m/s"
        return None

    def save_trace(self, path) -> None:
        """Ground truth per tick (.npz): `ee` rows [t_s, p_e (world), ZYX angles of the EE],
        `vehicle` rows [t_s, p_b (world), ZYX angles of the body]."""
        rows = lambda trace: np.array([[t, *p, *e] for t, p, e in trace], float)  # noqa: E731
        np.savez_compressed(path, ee=rows(self.ee_trace), vehicle=rows(self.vehicle_trace))

    def _final(self, values: list) -> float:
        if not values:
            return math.nan
        t = np.asarray(self.t_s[:len(values)])
        window = t >= t[-1] - FINAL_WINDOW_S + 1e-9
        return float(np.mean(np.asarray(values)[window]))

    def _rotor_saturation(self) -> dict:
        if self.rotors is None:
            return {}
        r = self.rotors
        return {"rotor_limits_n": [r.thrust_min_n, r.thrust_max_n] if r.has_limits else None,
                "rotor_saturated_s": [float(v) for v in self.rotor_saturated_s]}

    def settled(self) -> bool:
        """Stable, and the final EE errors within the band (not NaN)."""
        band = self.settled_band
        return bool(self.diverged_at_s is None
                    and self._final(self.ee_pos_err_m) <= band.ee_pos_err_m
                    and self._final(self.ee_rot_err_rad) <= band.ee_rot_err_rad)

    def summary(self, sim_time_s: float, wall_time_s: float, config: dict) -> dict:
        stable = self.diverged_at_s is None
        mx = lambda v: float(np.max(v)) if v else math.nan       # noqa: E731
        return {
            "stable": stable,
            "settled": self.settled(),
            "sim_time_s": sim_time_s,
            "wall_time_s": wall_time_s,
            "rtf": sim_time_s / wall_time_s if wall_time_s > 0 else math.inf,
            "ee_pos_err_max_m": mx(self.ee_pos_err_m),
            "ee_rot_err_max_rad": mx(self.ee_rot_err_rad),
            "ee_pos_err_final_m": self._final(self.ee_pos_err_m),
            "ee_rot_err_final_rad": self._final(self.ee_rot_err_rad),
            "ik_pos_err_max_m": mx(self.ik_pos_err_m),
            "ik_rot_err_max_rad": mx(self.ik_rot_err_rad),
            "rotor_thrust_min_n": self.rotor_min_n,
            "rotor_thrust_max_n": self.rotor_max_n,
            **self._rotor_saturation(),
            "joint_torque_max_nm": [float(v) for v in self.joint_torque_max_nm],
            "diverged_at_s": self.diverged_at_s,
            "divergence_reason": self.divergence_reason,
            "divergence_kind": (None if self.divergence_kind is None
                                else self.divergence_kind.value),
            "config": config,
        }
