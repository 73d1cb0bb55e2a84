"""Statistics the wire's reports share (the simulator's, the links', the controller's)."""

from __future__ import annotations

import numpy as np


def percentiles(values_ms) -> dict:
    v = np.asarray(values_ms, float)
    if not v.size:
        return {}
    return {f"p{p}": float(np.percentile(v, p)) for p in (50, 90, 99)} | {"max": float(v.max())}


def rate_hz(times_s) -> float | None:
    """Mean arrival rate over a series of wall-clock arrival times."""
    if len(times_s) < 2:
        return None
    return (len(times_s) - 1) / (times_s[-1] - times_s[0])
