"""The bench's in-process tick part by part (quadarm_sitl.bench.tick_cost): the reference
is clocked through the wrapper the controller and the loop are handed, and the parts add
up to the tick."""

import numpy as np
import pytest

from quadarm_sitl.bench.tick_cost import ClockedReference, PartClocks, tick_parts
from quadarm_sitl.config import load_run_config
from quadarm_sitl.flight.inputs import flight_start


def test_the_clocked_reference_answers_as_the_reference_and_counts_as_reference():
    reference = flight_start(load_run_config()).reference
    untouched = dict(vars(reference))
    clocks = PartClocks()
    clocked = ClockedReference(reference, clocks)
    for t_s in (0.0, 3.0, 7.5):
        for got, want in zip(clocked(t_s), reference(t_s)):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(clocked.acceleration(t_s), reference.acceleration(t_s))
        for got, want in zip(clocked.jerk_and_snap(t_s), reference.jerk_and_snap(t_s)):
            np.testing.assert_array_equal(got, want)
    assert clocks.seconds["reference"] > 0.0
    assert [p for p, s in clocks.seconds.items() if s and p != "reference"] == []
    assert vars(reference).keys() == untouched.keys()       # the reference is not patched


def test_a_clocked_flight_times_the_reference_and_its_parts_add_up_to_the_tick():
    cfg = load_run_config(overrides={"scenario": "builtin:short_hop"})
    r = tick_parts(cfg)
    assert r["stable"] and r["ticks"] > 0
    assert r["parts_us"]["reference"] > 0.0
    assert sum(r["parts_us"].values()) == pytest.approx(r["tick_us"], rel=0.02)
