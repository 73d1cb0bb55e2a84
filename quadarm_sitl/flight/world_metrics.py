"""What the world did in a flight, for the summary's `world` key (null in still air).

Per tick, from the plant's `WorldState`: the peak wind speed at the vehicle, the peak and
the mean (over the ticks in contact) contact force, the time in contact (one tick per tick
with the EE behind the surface), the time the payload was held, the peak push, and what
became of the payload's grasp (the last tick's: null without a payload, `pending` when
the flight ended before the grasp time, `grasped` or `missed`, with the EE point's distance
from the payload when it was tried).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from quadarm_sim.world_spec import GRASP_PENDING, NO_PAYLOAD

if TYPE_CHECKING:
    from quadarm_sim.world import WorldState


@dataclass
class WorldMetrics:
    tick_s: float
    wind_speed_max_m_s: float = 0.0
    contact_force_max_n: float = 0.0
    contact_force_sum_n: float = 0.0
    contact_ticks: int = 0
    payload_held_ticks: int = 0
    push_force_max_n: float = 0.0
    payload_grasp: str = NO_PAYLOAD
    payload_grasp_distance_m: float = 0.0

    def record(self, state: WorldState) -> None:
        self.wind_speed_max_m_s = max(self.wind_speed_max_m_s,
                                      math.hypot(*state.wind_world_m_s))
        if state.penetration_m > 0.0:
            f = math.hypot(*state.contact_force_world_n)
            self.contact_ticks += 1
            self.contact_force_sum_n += f
            self.contact_force_max_n = max(self.contact_force_max_n, f)
        self.payload_held_ticks += int(state.payload_held)
        self.push_force_max_n = max(self.push_force_max_n,
                                    math.hypot(*state.push_vehicle_world[:3]),
                                    math.hypot(*state.push_ee_world[:3]))
        self.payload_grasp = state.payload_grasp
        self.payload_grasp_distance_m = state.payload_grasp_distance_m

    def summary(self) -> dict:
        n = self.contact_ticks
        return {"wind_speed_max_m_s": self.wind_speed_max_m_s,
                "contact_force_max_n": self.contact_force_max_n,
                "contact_force_mean_n": self.contact_force_sum_n / n if n else 0.0,
                "contact_time_s": n * self.tick_s,
                "payload_held_s": self.payload_held_ticks * self.tick_s,
                "push_force_max_n": self.push_force_max_n,
                "payload_grasp": None if self.payload_grasp == NO_PAYLOAD else self.payload_grasp,
                "payload_grasp_distance_m": (
                    None if self.payload_grasp in (NO_PAYLOAD, GRASP_PENDING)
                    else self.payload_grasp_distance_m)}
