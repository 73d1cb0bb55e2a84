"""The controller contract: what a flight controller is given and what it must do.

A controller flown by quadarm-sitl, in process or over the wire, is any class that

- is built as `Controller(vehicle, rates, reference)`:
    `vehicle`   the vehicle's data sheet (`quadarm_sim.vehicle.VehicleParams`: body mass and
                inertia, rotor geometry and limits, the arm's DH table, link masses, joint
                and torque limits, the sensors' noise; SI units, world z-up, body FLU);
    `rates`     the run's `Rates` (control, pose and joint rates, Hz; dt = 1 / control);
    `reference` the desired end-effector trajectory of the scenario: `reference(t_s)` gives
                `(x_e_d, x_e_d_dot)`, each (6): [p_e (world z-up, m), ZYX Euler angles of
                the EE frame (rad)] and their time derivatives; `reference.acceleration(t_s)`
                gives x_e_d_ddot (6), from the same polynomials (docs/scenarios.md);
- steps once per control tick as `step(t_s, measurements) -> Commands`, with the frozen
  `Measurements` (the latest pose and joint samples and their stamps) and `Commands` (the
  four rotor thrusts, eq. 15 numbering, N; the five joint torques, N m) of
  `quadarm_iface.types`; what it returns is checked by `checked_commands` (a `Commands`,
  four and five finite numbers) on every path, and a step that raises or returns anything
  else ends the flight through the failsafe with the reason (docs/controllers.md);
- and may offer `internals() -> dict[str, float | list[float]]`: named values of its own
  for the flight log (topic /controller/internals). The paper's controller gives the
  CLIK error there as "clik_error" (6), which the summary's CLIK metrics read; a
  controller without it simply has none.

The bridge calls nothing else: no wire code, no configuration. The paper's controller
(`quadarm_sitl.controller.PaperController`) is one implementation; `examples/` has a
small one, and docs/controllers.md walks through writing one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .types import Commands, Measurements

class Reference(Protocol):
    """The desired EE trajectory a controller is given (see the module's docstring)."""

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray]: ...

    def acceleration(self, t_s: float) -> np.ndarray: ...


@dataclass(frozen=True)
class Rates:
    """The run's rates (Hz): the controller steps at `control_hz`; a new pose sample
    arrives every control_hz / pose_hz ticks, a new joint sample every control_hz /
    joint_hz ticks (their stamps in `Measurements` say which are new)."""
    control_hz: float
    pose_hz: float
    joint_hz: float

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control_hz


@runtime_checkable
class Controller(Protocol):
    def step(self, t_s: float, measurements: Measurements) -> Commands:
        """Commands for the tick at sim time t_s (held until the next tick)."""


class InvalidCommands(ValueError):
    """What a controller's step returned is not commands; the message names the field."""


_FIELDS = (("rotor_thrust_n", 4), ("joint_torque_nm", 5))


def checked_commands(value) -> Commands:
    """The one check of a step's answer, at the contract's boundary (in process, and in
    the controller process before the wire): a `Commands` whose `rotor_thrust_n` holds 4
    and `joint_torque_nm` 5 finite numbers, returned as float arrays of those shapes.
    Anything else raises InvalidCommands naming the field (the limits are the vehicle's
    and act later, on every path alike)."""
    if not isinstance(value, Commands):
        raise InvalidCommands(f"step() returned {type(value).__name__}, not "
                              "quadarm_iface.types.Commands")
    arrays = []
    for name, n in _FIELDS:
        raw = getattr(value, name)
        try:
            a = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise InvalidCommands(f"{name} is not {n} numbers: {raw!r:.80}") from None
        if a.shape != (n,):
            raise InvalidCommands(f"{name} has shape {a.shape}, not ({n},)")
        if not np.isfinite(a).all():
            i = int(np.flatnonzero(~np.isfinite(a))[0])
            raise InvalidCommands(f"{name}[{i}] is {a[i]}")
        arrays.append(a)
    if arrays[0] is value.rotor_thrust_n and arrays[1] is value.joint_torque_nm:
        return value               # float arrays already: as they are
    return Commands(*arrays)


def internals_of(controller) -> dict | None:
    """The controller's named internals of its last step, or None if it offers none."""
    method = getattr(controller, "internals", None)
    return method() if callable(method) else None
