"""The controller's answers as the simulator receives them, by tick (the 16-bit Tick of the
joint bus already unwrapped against the tick flown): rotor setpoints (HIL_ACTUATOR_CONTROLS),
joint torques (JointTorque A/B/C) and internals (the telemetry). The links
(quadarm_sitl.wire.sim_links) ask only this: is tick k's answer complete, take it, or take
the newest complete one."""

from __future__ import annotations

import numpy as np

from quadarm_iface.telemetry import Internals
from quadarm_iface.types import Commands


class AnswerStore:
    def __init__(self, telemetry: bool):
        self.telemetry = telemetry     # the internals are part of a complete answer
        self._rotors: dict[int, np.ndarray] = {}
        self._torques: dict[int, np.ndarray] = {}
        self._internals: dict[int, Internals | None] = {}

    def put_rotors(self, tick: int, thrust_n: np.ndarray) -> None:
        self._rotors[tick] = thrust_n

    def put_torques(self, tick: int, torque_nm: np.ndarray) -> None:
        self._torques[tick] = torque_nm

    def put_internals(self, tick: int, values: Internals | None) -> None:
        self._internals[tick] = values

    def has_commands(self, k: int) -> bool:
        """Tick k's rotor setpoints and joint torques are in."""
        return k in self._rotors and k in self._torques

    def has_internals(self, k: int) -> bool:
        return k in self._internals

    def complete(self, k: int) -> bool:
        """Tick k's whole answer is in: the commands and, when expected, the internals."""
        return self.has_commands(k) and (k in self._internals or not self.telemetry)

    def take(self, k: int) -> tuple[Commands, Internals | None]:
        """Tick k's answer (complete), removed from the store."""
        return (Commands(self._rotors.pop(k), self._torques.pop(k)),
                self._internals.pop(k, None))

    def newest(self) -> tuple[int, Commands] | None:
        """The newest tick whose commands are in, and those commands; they and every older
        tick's are removed (their internals stay until `take_internals`)."""
        ticks = [k for k in self._rotors if k in self._torques]
        if not ticks:
            return None
        k = max(ticks)
        reply = Commands(self._rotors[k], self._torques[k])
        for store in (self._rotors, self._torques):
            for old in [t for t in store if t <= k]:
                del store[old]
        return k, reply

    def take_internals(self, k: int) -> Internals | None:
        """Tick k's internals (None when they did not come), and older ones dropped."""
        values = self._internals.pop(k, None)
        for old in [t for t in self._internals if t < k]:
            del self._internals[old]
        return values
