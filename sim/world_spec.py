"""The world a scenario asks for, as data (no Pinocchio: the configuration and the analysis
load it): the wind (sim.wind), a payload at the EE, a surface and pushes (sim.contact).
The plant's `World` (sim.world) makes it act."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .contact import Push, Surface
from .wind import WindParams


@dataclass(frozen=True)
class Payload:
    """A point mass (and optional inertia about its CoM, EE axes) held at the EE from
    grasp_s until release_s; its CoM at com_ee_m in the EE frame."""
    mass_kg: float
    grasp_s: float = 0.0
    release_s: float = math.inf
    inertia_diag_kg_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    com_ee_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    told: bool = False        # the controller's model carries it too (while held)

    def held(self, t_s: float) -> bool:
        return self.grasp_s <= t_s < self.release_s


@dataclass(frozen=True)
class WorldSpec:
    wind: WindParams | None = None
    payload: Payload | None = None
    surface: Surface | None = None
    pushes: tuple[Push, ...] = ()

    @property
    def empty(self) -> bool:
        return (self.wind is None and self.payload is None and self.surface is None
                and not self.pushes)
