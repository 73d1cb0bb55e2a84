"""The waits of both processes: bounded polling, then sleeping.

Sleeping in select() until a message is due costs a wake-up (about 0.1 ms on these VMs)
and a cold core; polling spares both, at the price of a busy core. So each wait polls for a
short, bounded time and then sleeps: real time for the last `realtime_spin_s` before a
message is due, lockstep for the first `lockstep_spin_s` of a wait for an answer (the
other process's step). The polls yield the CPU (sched_yield) to any other runnable
process, so that pairs and sweeps sharing the cores never starve each other.
"""

from __future__ import annotations

import os
import select
import time


def wait_readable(fds: list, until: float, poll_from: float) -> list:
    """Wait until one of `fds` is readable or the clock (perf_counter) reaches `until`:
    asleep in select() before `poll_from`, polling after it. Returns the readable ones."""
    now = time.perf_counter()
    if poll_from > now:
        ready = select.select(fds, [], [], max(0.0, min(until, poll_from) - now))[0]
        if ready:
            return ready
    while time.perf_counter() < until:
        ready = select.select(fds, [], [], 0.0)[0]
        if ready:
            return ready
    return select.select(fds, [], [], 0.0)[0]     # a last look: a stopped process's deadline
                                                   # passes while its data waits


def wait_readable_spin_first(fds: list, until: float, spin_s: float) -> list:
    """Wait until one of `fds` is readable or the clock (perf_counter) reaches `until`:
    polling for the first `spin_s` (each poll followed by sched_yield, so that any other
    runnable process on this CPU goes first), asleep in select() after it. What is
    readable is always looked at once, however late the wait is (a process stopped and
    continued)."""
    spin_until = min(until, time.perf_counter() + spin_s)
    while time.perf_counter() < spin_until:
        ready = select.select(fds, [], [], 0.0)[0]
        if ready:
            return ready
        os.sched_yield()
    return select.select(fds, [], [], max(0.0, until - time.perf_counter()))[0]
