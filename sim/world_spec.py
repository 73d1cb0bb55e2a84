"""The world a scenario asks for, as data (no Pinocchio: the configuration and the analysis
load it): the wind (sim.wind), a payload at the EE, a surface and pushes (sim.contact).
The plant's `World` (sim.world) makes it act."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .contact import Push, Surface
from .wind import WindParams


GRASP_TOLERANCE_M = 0.03     # the default reach of a grasp: EE point to payload, metres
EE_REFERENCE_AT_GRASP = "ee_reference_at_grasp"   # a place: where the EE reference is at grasp_s

# What became of a payload's grasp (the world's state, the log, the summary)
NO_PAYLOAD, GRASP_PENDING, GRASPED, GRASP_MISSED = "none", "pending", "grasped", "missed"
GRASP_OUTCOMES = (NO_PAYLOAD, GRASP_PENDING, GRASPED, GRASP_MISSED)


@dataclass(frozen=True)
class Payload:
    """A point mass (and optional inertia about its CoM, EE axes) that sits at
    position_world_m (world z-up; or EE_REFERENCE_AT_GRASP: where the scenario's EE
    reference is at grasp_s) until grasp_s. The grasp is tried then, once: it takes when
    the EE point is within grasp_tolerance_m of that place, and the EE holds the payload
    until release_s, its CoM at com_ee_m in the EE frame; a missed grasp leaves it where
    it sits."""
    mass_kg: float
    position_world_m: tuple[float, float, float] | str
    grasp_s: float = 0.0
    release_s: float = math.inf
    grasp_tolerance_m: float = GRASP_TOLERANCE_M
    inertia_diag_kg_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    com_ee_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    told: bool = False        # the controller's model carries it too (over the plan)

    def planned(self, t_s: float) -> bool:
        """Whether the plan has it held at t_s (from grasp_s until release_s); the plant
        holds it then only if the grasp took (sim.world)."""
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
