"""Real-time pacing: ticks on a schedule of absolute deadlines, `origin + k * period`
(a late tick starts at once, the schedule is not moved), and the deadline-miss rule that
counts them: a tick is missed when it starts more than one period after its deadline.

The simulator counts its own ticks so (`wire.realtime.deadline_misses`,
quadarm_sitl.wire.sim_links); the bench's baseline and the real-time tests' gate measure
the machine with `pacing_loop`, a bare loop that sleeps in select() as the simulator
does."""

from __future__ import annotations

import select
import time
from typing import Callable, NamedTuple

import numpy as np


def lateness_s(starts_s, origin_s: float, period_s: float) -> np.ndarray:
    """How late each tick started after its deadline, s (tick k's is origin + k period)."""
    starts = np.asarray(starts_s, dtype=float)
    return starts - origin_s - np.arange(len(starts)) * period_s


def missed(lateness: np.ndarray, period_s: float) -> np.ndarray:
    """The deadline-miss rule, tick by tick."""
    return lateness > period_s


def deadline_misses(starts_s, origin_s: float, period_s: float) -> tuple[int, float]:
    """The ticks missed, and their share of all ticks, % (0 with no tick)."""
    n = int(np.sum(missed(lateness_s(starts_s, origin_s, period_s), period_s)))
    return n, 100.0 * n / max(len(starts_s), 1)            # correctly rounded


class PacedTicks(NamedTuple):
    origin_s: float            # the schedule's start (time.perf_counter)
    starts_s: np.ndarray       # when each tick started (time.perf_counter)


def pacing_loop(period_s: float, keep_going: Callable[[int], bool],
                work: Callable[[], None] = lambda: None) -> PacedTicks:
    """Tick k while `keep_going(k)`: sleep (select) until its deadline, note its start,
    then `work()`."""
    starts = []
    origin = time.perf_counter()
    while keep_going(len(starts)):
        deadline = origin + len(starts) * period_s
        while (left := deadline - time.perf_counter()) > 0:
            select.select([], [], [], left)
        starts.append(time.perf_counter())
        work()
    return PacedTicks(origin, np.asarray(starts, dtype=float))
