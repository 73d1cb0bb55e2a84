"""No silent regression of what a flight costs: the in-process tick of the paper task,
measured in this test's own process in units of one Pinocchio forward-dynamics call (ABA)
on the run's model, both in CPU time (a ratio, not a wall time: other processes on the
machine do not count), must stay within twice the target of 60 ABA units.

CPU time keeps other processes' time out, not their effect on this one: beside the suite's
other worker (shared caches) the same tick read 130 units against 108-114 quiet. So the
module runs in the README's second phase, with the machine to itself (marker `alone`)."""

import numpy as np
import pinocchio as pin
import pytest

from quadarm_sim.plant import Plant
from quadarm_sitl.config import load_run_config
from quadarm_sitl.flight.tick_cost import tick_cpu_in_aba_units

pytestmark = pytest.mark.alone

TARGET_ABA = 60.0
BOUND_ABA = 2 * TARGET_ABA
TICKS = 1500                   # the paper task's first 6 s (the helix under way)


def test_the_in_process_tick_costs_at_most_twice_its_target_in_aba_units():
    r = tick_cpu_in_aba_units(load_run_config(), flights=5, ticks=TICKS)
    assert r["tick_aba"] <= BOUND_ABA, r


def test_the_measure_sees_a_deliberate_slowdown(monkeypatch):
    """The same measure with BOUND_ABA more ABA calls in every plant step: over the bound
    whatever the tick costs without them, so a slowdown of that size would fail above."""
    step = Plant.step

    def slow_step(plant, *args):
        data, zero = plant.model.createData(), np.zeros(plant.model.nv)
        for _ in range(int(BOUND_ABA)):
            pin.aba(plant.model, data, plant.q, plant.v, zero)
        step(plant, *args)
    monkeypatch.setattr(Plant, "step", slow_step)
    r = tick_cpu_in_aba_units(load_run_config(), flights=1, ticks=TICKS)
    assert r["tick_aba"] > BOUND_ABA, r
