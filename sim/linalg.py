"""Small dense solves at the cost of the LAPACK call alone.

`np.linalg.solve` spends about 3 of its 4 us on a 6x6 system in Python: the errstate
context it opens to turn a singular matrix into LinAlgError. The gufunc under it is the
same LAPACK gesv, so `solve` here returns the same bits; a singular matrix gives inf or
nan (which the divergence checks catch) instead of raising.
"""

from __future__ import annotations

import numpy as np

try:
    from numpy.linalg import _umath_linalg

    _solve1 = _umath_linalg.solve1
except (ImportError, AttributeError):        # another numpy: the public, slower path
    _solve1 = None


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with a @ x = b, for a square `a` and a vector `b`."""
    if _solve1 is None:
        return np.linalg.solve(a, b)
    return _solve1(a, b)
