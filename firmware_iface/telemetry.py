"""The controller's internals on the wire (SPEC.md, DEBUG_FLOAT_ARRAY "CTRL"): the paper
controller's layout (array_id 1, INTERNALS_LAYOUT), none (array_id 0), or any named floats
and arrays a controller's `internals()` returns (array_id 2).

The layout, the names in the order of the controller's first answer and their sizes, goes
once, before the first array, as a STATUSTEXT of severity MAV_SEVERITY_INFO and id 3:
`internals: f_z a_cmd:3 err:6` (a name alone is one float, `name:n` an array of n). Each
answer then carries DEBUG_FLOAT_ARRAY name "CTRL", array_id 2, the values flattened in
that order, float32; at most 58 values (the message's size): names past that are not sent.
"""

from __future__ import annotations

import math
import re

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

INTERNALS_NAME = b"CTRL"          # DEBUG_FLOAT_ARRAY.name of every telemetry message
NAMED_ARRAY_ID = 2
LAYOUT_TEXT_ID = 3
LAYOUT_SEVERITY = mavlink2.MAV_SEVERITY_INFO
LAYOUT_PREFIX = "internals:"
MAX_VALUES = 58                   # DEBUG_FLOAT_ARRAY.data
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*$")

# The one form of a controller's internals from its step to the codec and the log: each
# name a float or a 1-D array of floats (a numpy array or a list: what the controller made
# is passed on, not converted, until the codec flattens it or the log writes it).
Internals = dict[str, "float | list[float] | np.ndarray"]


def named_values(values: dict | None) -> Internals:
    """A controller's internals as the log keeps them: each name a float or a list of
    floats; values that are not numbers (or arrays of them), or names that are not
    identifiers, are left out."""
    out = {}
    for name, value in (values or {}).items():
        if not isinstance(name, str) or not _NAME.match(name):
            continue
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            continue
        if a.ndim == 0:
            out[name] = float(a)
        elif a.ndim == 1:
            out[name] = [float(v) for v in a]
    return out


Layout = tuple[tuple[str, int | None], ...]     # (name, n), n None for one float


def layout_of(values: Internals) -> Layout:
    """The names and sizes of `values` (named_values), as many as fit in MAX_VALUES."""
    layout, used = [], 0
    for name, v in values.items():
        n = None if isinstance(v, float) else len(v)
        if used + (n or 1) > MAX_VALUES:
            break
        layout.append((name, n))
        used += n or 1
    return tuple(layout)


def layout_text(layout: Layout) -> str:
    return LAYOUT_PREFIX + "".join(f" {name}" if n is None else f" {name}:{n}"
                                   for name, n in layout)


def parse_layout(text: str) -> Layout | None:
    """The layout a STATUSTEXT announces, None when the text is not one (or is malformed)."""
    if not text.startswith(LAYOUT_PREFIX):
        return None
    layout, used = [], 0
    for item in text[len(LAYOUT_PREFIX):].split():
        name, sep, n = item.partition(":")
        if not _NAME.match(name) or (sep and not n.isdigit()) or (sep and int(n) < 1):
            return None
        size = int(n) if sep else None
        used += size or 1
        layout.append((name, size))
    return tuple(layout) if used <= MAX_VALUES else None


def named_message(time_usec: int, values: Internals, layout: Layout):
    """DEBUG_FLOAT_ARRAY array_id 2 with `values` in `layout` (a name missing: NaN)."""
    data = []
    for name, n in layout:
        v = values.get(name)
        if n is None:
            data.append(float(v) if isinstance(v, float) else math.nan)
        else:
            row = list(v) if isinstance(v, list) and len(v) == n else [math.nan] * n
            data += row
    data += [0.0] * (MAX_VALUES - len(data))
    return mavlink2.MAVLink_debug_float_array_message(time_usec, INTERNALS_NAME,
                                                      NAMED_ARRAY_ID, data)


def named_from(msg, layout: Layout) -> Internals:
    """The values an array_id 2 message carries, by the layout."""
    out, i = {}, 0
    for name, n in layout:
        if n is None:
            out[name] = float(msg.data[i])
            i += 1
        else:
            out[name] = [float(x) for x in msg.data[i:i + n]]
            i += n
    return out


# Controller -> simulator telemetry (SITL only, for the flight log): the controller's
# internals of each tick in one DEBUG_FLOAT_ARRAY, name "CTRL", array_id 1,
# time_usec = the tick answered, sent just before that tick's HIL_ACTUATOR_CONTROLS.
INTERNALS_LAYOUT = (("x_e_d", 6), ("zeta_r", 9), ("zeta_r_dot", 9), ("clik_error", 6),
                    ("f_z_n", 1), ("theta_r_rad", 1), ("phi_r_rad", 1), ("alpha", 11),
                    ("M_norm", 1), ("M0_norm", 1), ("sigma_b_clik", 2))


_LAYOUT_NAMES = frozenset(name for name, _n in INTERNALS_LAYOUT)


def in_layout(values: Internals | None) -> Internals | None:
    """`values` when it holds every name of INTERNALS_LAYOUT (the telemetry and the log
    carry that layout), else None."""
    if values is None or not values.keys() >= _LAYOUT_NAMES:
        return None
    return values


def internals_message(time_usec: int, values: Internals | None):
    """The telemetry of one answer: array_id 1 with the internals in INTERNALS_LAYOUT, or
    array_id 0 (all zeros) when the controller has none in that layout."""
    values = in_layout(values)
    data = []
    if values is not None:
        for name, n in INTERNALS_LAYOUT:
            v = values[name]
            data += [float(v)] if n == 1 else [float(x) for x in v]
    data += [0.0] * (MAX_VALUES - len(data))
    return mavlink2.MAVLink_debug_float_array_message(time_usec, INTERNALS_NAME,
                                                      0 if values is None else 1, data)


def loggable(values: dict | None) -> Internals | None:
    """A controller's `internals()` as the log and the telemetry take them: the paper's
    layout as it is, any other names as `named_values`, None when there are none."""
    if values is None or in_layout(values) is not None:
        return values
    return named_values(values) or None


def internals_from(msg) -> Internals | None:
    """The internals a telemetry message carries (None for array_id 0: none)."""
    if msg.array_id != 1:
        return None
    out, i = {}, 0
    for name, n in INTERNALS_LAYOUT:
        chunk = [float(x) for x in msg.data[i:i + n]]
        out[name] = chunk[0] if n == 1 else chunk
        i += n
    return out
