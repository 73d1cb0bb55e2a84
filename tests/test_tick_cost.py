"""No silent regression of what a flight costs: the in-process tick of the paper task, in
units of one Pinocchio forward-dynamics call (ABA) on the run's model, counted in
instructions by valgrind's callgrind (quadarm_sitl.bench.instructions), must stay within
BOUND_ABA.

The count is the same whatever else the machine runs (it repeats to within 1e-4; the same
code imported from two places differs by 1e-3), so this bound can only fail for a change
of the code: CPU time, which follows the machine's load, could not be bounded that
tightly. The tick counts about 76 units (the default profile, the first 6 s of the paper
task); the bound leaves it 18 % for work a change adds honestly, and a change that needs
more raises it here and says why (docs/bench.md). The measure runs in the second phase
(marker `alone`) only for its length: about 70 s under callgrind."""

import shutil

import pytest

from quadarm_sitl.bench.instructions import tick_instructions_in_aba_units

pytestmark = [pytest.mark.alone,
              pytest.mark.skipif(shutil.which("valgrind") is None,
                                 reason="valgrind (Debian's package) is not installed")]

BOUND_ABA = 90.0
TICKS = 1500                   # the paper task's first 6 s (the helix under way)


def test_the_in_process_tick_counts_at_most_its_bound_in_aba_units():
    r = tick_instructions_in_aba_units(ticks=TICKS)
    assert r["tick_aba"] <= BOUND_ABA, r


def test_the_measure_sees_a_deliberate_slowdown():
    """The same count with 30 more ABA calls in every plant step (a third of the bound):
    over the bound from a tick that counts 76 units without them, so a slowdown of that
    size would fail above. 250 ticks: the calls cost what they cost from the first tick."""
    r = tick_instructions_in_aba_units(ticks=250, calls=2000, slowdown_aba=30)
    assert r["tick_aba"] > BOUND_ABA, r
    assert r["tick_aba"] - tick_instructions_in_aba_units(ticks=250, calls=2000)["tick_aba"] \
        >= 30, r
