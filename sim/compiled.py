"""Compiled small-array algebra: numba's `njit`, cached on disk.

A tick of the paper's controller and of the metrics is a few dozen operations on 3- to
11-element arrays. Each numpy call costs about a microsecond of Python wrapping whatever it
computes, so a profile of a flight showed that wrapping, not the arithmetic or the physics
(Pinocchio's C++), dominating the tick (docs/bench.md). `jit(fn)` compiles `fn` as it is
written: its numpy source stays the one a reader checks against the paper's equation, and
the compiled function computes the same IEEE double operations (no fastmath; numpy's error
model: a division by zero gives inf or NaN, as numpy does, not an exception).

The machine code is cached next to the sources (numba's `cache=True`; under
NUMBA_CACHE_DIR where the package's folder is read-only): the first flight after an
install compiles for a few seconds, later ones load it. NUMBA_DISABLE_JIT=1 runs the
plain Python (for a debugger).
"""

from __future__ import annotations

import numba


def jit(fn):
    """`fn` compiled by numba (nopython, cached on disk, numpy's error model)."""
    return numba.njit(cache=True, error_model="numpy")(fn)
