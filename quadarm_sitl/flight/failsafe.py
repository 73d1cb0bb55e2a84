"""What flies when the controller's commands do not: the failsafe and the vehicle's limits
(SPEC.md, "Staleness and failsafe"), and the injected sensor dropouts. Parts of the tick
loop (quadarm_sitl.flight.loop), each with its own accounts."""

from __future__ import annotations

from typing import Callable

import numpy as np

from quadarm_iface.types import Commands, Measurements

from quadarm_sitl.config import RunConfig


class Failsafe:
    """Which commands fly (SPEC.md, staleness and failsafe): the controller's, saturated to
    the vehicle's limits; the last ones held while none is new; hover share and a limp arm
    once they are `stale_after_s` old or the controller failed (`engage`), flown for
    `hold_s` before the run ends. The commands it is given are checked already (finite,
    4 and 5 of them: quadarm_iface.controller.checked_commands, the simulator's receive)."""

    def __init__(self, cfg: RunConfig, start_clock: float, recorder=None):
        v = cfg.vehicle
        self.stale_after_s, self.hold_s = cfg.wire.stale_after_s, cfg.wire.failsafe_hold_s
        self.hover = Commands(np.full(4, v.hover_thrust_n), np.zeros(5))
        self.thrust_range = ((v.rotors.thrust_min_n, v.rotors.thrust_max_n)
                             if v.rotors.has_limits else None)      # a vehicle without: none
        self.torque_limit = v.arm.joint_torque_limit_nm
        self.recorder = recorder
        self.engaged: dict | None = None
        self.ends_at: float | None = None
        self.held: Commands | None = None
        self.fresh_at = start_clock        # when the last answer came (sim or wall time)
        self.missed = 0                    # ticks without a new answer
        self.failsafe_ticks = 0
        self.saturated_commands = 0
        self.max_command_age_s = 0.0

    def engage(self, t: float, age_s: float, reason: str) -> None:
        if self.engaged is not None:
            return
        self.engaged = {"engaged_at_s": t, "commands_age_s": age_s, "reason": reason,
                        "action": "rotors at hover share, joint torques zero"}
        self.ends_at = t + self.hold_s
        if self.recorder:
            self.recorder.event(t, "failsafe", **self.engaged)

    def saturate(self, cmd: Commands) -> Commands:
        """The vehicle's limits (thrust per rotor, joint torque), counted: the only limits
        that act on the commands, on every path."""
        f, tau = cmd.rotor_thrust_n, cmd.joint_torque_nm
        if self.thrust_range is not None:
            lo, hi = self.thrust_range
            if not (f.min() >= lo and f.max() <= hi):
                f = f.clip(lo, hi)
        if not (abs(tau).max() <= self.torque_limit):
            tau = tau.clip(-self.torque_limit, self.torque_limit)
        if f is cmd.rotor_thrust_n and tau is cmd.joint_torque_nm:
            return cmd
        self.saturated_commands += 1
        return Commands(f, tau)

    def commands(self, t: float, now: float, new: Commands | None) -> tuple[Commands, str]:
        """The commands flown at tick time t (`now` on the staleness clock) and their
        source: "controller", "held" or "failsafe"."""
        if new is not None:
            self.held, self.fresh_at = new, now
        else:
            self.missed += 1
        age = now - self.fresh_at
        self.max_command_age_s = max(self.max_command_age_s, age)
        if self.engaged is None and age >= self.stale_after_s:
            self.engage(t, age, "controller commands stale")
        if self.engaged is not None:
            self.failsafe_ticks += 1
            return self.hover, "failsafe"
        if self.held is None:
            return self.hover, "failsafe"
        return self.saturate(self.held), ("controller" if new is not None else "held")


class SensorFaults:
    """Injected sensor dropouts ([faults] sensor.*): no pose sample is sent in the pose
    window; joints go out held (JointFresh = 0) in the joint window; counted."""

    def __init__(self, cfg: RunConfig, on_fault: Callable[[str, str], None]):
        self.pose_window = cfg.faults.pose_dropout_s
        self.joint_window = cfg.faults.joint_dropout_s
        self.on_fault = on_fault
        self.counts = {"pose_samples_dropped": 0, "joint_ticks_held": 0}
        self._held_q = None

    def apply(self, t: float, meas: Measurements, pose_new: bool, joint_new: bool):
        w = self.pose_window
        if w and w[0] <= t < w[1] and pose_new:
            self.counts["pose_samples_dropped"] += 1
            self.on_fault("sensor.pose", "dropout")
            pose_new = False
        w = self.joint_window
        if w and w[0] <= t < w[1]:
            if self._held_q is None:
                self._held_q = meas.q_joint_rad
            self.counts["joint_ticks_held"] += 1
            meas = Measurements(meas.t_s, meas.pose_stamp_s, meas.p_world_m, meas.euler_zyx_rad,
                                meas.joint_stamp_s, self._held_q)
            joint_new = False
        else:
            self._held_q = None
        return meas, pose_new, joint_new
