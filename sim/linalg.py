"""Small dense solves that fail loudly on a singular matrix.

`solve(a, b, what)` is `np.linalg.solve` (LAPACK gesv): the same bits for a regular
matrix; for a singular one (gesv meets an exactly zero pivot) it raises
`SingularMatrixError` naming the matrix (`what`) instead of returning inf or NaN. The
callers add where it happened (the CLIK its configuration, the attitude controller its
Euler angles).
"""

from __future__ import annotations

import numpy as np


class SingularMatrixError(np.linalg.LinAlgError):
    """A linear system whose matrix is singular; the message names the matrix."""


def solve(a: np.ndarray, b: np.ndarray, what: str = "the matrix") -> np.ndarray:
    """x with a @ x = b, for a square `a` and a vector `b`; `what` names `a` in the error."""
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        matrix = np.array2string(np.asarray(a), precision=6)
        raise SingularMatrixError(f"{what} is singular (LAPACK gesv found a zero pivot); "
                                  f"matrix:\n{matrix}") from None
