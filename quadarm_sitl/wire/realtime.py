"""Real-time helpers of both processes: a CPU each, and waits that poll near a deadline.

On a 2-core host the kernel likes to wake the receiver of a datagram on the sender's core
(wake-affine), so the two processes preempt each other mid-send: the answer's sends took
0.6 ms instead of 0.08 ms (measured, docs/bench.md). One CPU each stops that. Sleeping in
select() until a message is due costs a wake-up (about 0.1 ms on these VMs) and a cold
core; polling for the last `realtime_spin_s` spares both, at the price of a busy core.
"""

from __future__ import annotations

import os
import select
import time


def pin_to_cpu(role: str, instance: int, setting: str) -> int | None:
    """`setting` "auto": the simulator on the (2 instance)-th usable CPU, the controller on
    the next one (modulo their number), when there are two or more; "off": untouched.
    Returns the CPU taken, or None."""
    if setting != "auto" or not hasattr(os, "sched_setaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    cpu = cpus[(2 * instance + (role == "controller")) % len(cpus)]
    os.sched_setaffinity(0, {cpu})
    return cpu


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
    return []
