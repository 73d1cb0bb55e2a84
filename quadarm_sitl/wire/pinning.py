"""`cpu_affinity = "pin"`: the simulator and the controller on a CPU each.

On a 2-core host the kernel likes to wake the receiver of a datagram on the sender's core
(wake-affine), so the two processes preempt each other mid-send. Pinning helps one pair
alone on a quiet machine; with more pairs than CPU pairs it piles them on the same CPUs,
so it is off by default (docs/bench.md).
"""

from __future__ import annotations

import os


def pin_to_cpu(role: str, instance: int, setting: str) -> int | None:
    """`setting` "pin": the simulator on the (2 instance)-th usable CPU, the controller on
    the next one (modulo their number), when there are two or more; "off": untouched.
    Returns the CPU taken, or None."""
    if setting != "pin" or not hasattr(os, "sched_setaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    cpu = cpus[(2 * instance + (role == "controller")) % len(cpus)]
    os.sched_setaffinity(0, {cpu})
    return cpu
