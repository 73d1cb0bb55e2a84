"""The tick window both sides of the wire share (firmware_iface/SPEC.md): which tick a
16-bit Tick of the joint bus names, and whether it is one to take. Frames of ticks up to
`late_ticks` (a second of ticks) older than the reference are late but real (re-sends,
delays); older ones, and ticks beyond what the sender can have reached, are dropped. Both
sides key what they keep by the unwrapped tick."""

from __future__ import annotations

from quadarm_iface.joint_bus import TICK_MODULO, ticks_ahead


class TickWindow:
    def __init__(self, control_rate_hz: float):
        self.late_ticks = round(control_rate_hz)     # 1 s of ticks

    @staticmethod
    def unwrap(tick16: int, near: int) -> int:
        """The tick that `tick16` names, taken as the one nearest to tick `near`."""
        return near + ticks_ahead(tick16, near % TICK_MODULO)

    def flown(self, tick16: int, current: int) -> int | None:
        """The simulator's rule: the tick a JointTorque's Tick names when it is one flown,
        the `current` tick or one at most `late_ticks` older; None for any other."""
        k = self.unwrap(tick16, current)
        return k if current - self.late_ticks <= k <= current and k >= 0 else None

    def heard(self, k: int, last_answered: int, newest: int, ahead_allowance: float) -> bool:
        """The controller's rule, for a JointState of tick k (unwrapped near the `newest`
        heard): not older than `late_ticks` before the tick last answered (re-sends and late
        duplicates are in), no tick before 0, and not more than `late_ticks` plus
        `ahead_allowance` after the newest tick heard."""
        return k >= max(0, last_answered - self.late_ticks) and \
            k - newest <= self.late_ticks + ahead_allowance
