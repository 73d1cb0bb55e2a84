"""Small dense solves that fail loudly on a singular matrix, through Eigen (eigenpy, the
Python binding Pinocchio itself ships on): a 6x6 solve costs a third of what
`np.linalg.solve` costs on these sizes, where numpy's Python wrapper dominates.

- `solve(a, b, what)`: a square `a`, by Eigen's full-pivoting LU;
- `solve_spd(a, b, what)`: a symmetric positive definite `a` (J J^T of the CLIK), by
  Eigen's Cholesky (LLT).
On a singular matrix (the LU finds it not invertible; the Cholesky meets a non-positive
pivot) each raises `SingularMatrixError` naming the matrix (`what`) instead of returning
inf or NaN. The callers add where it happened (the CLIK its configuration, the attitude
controller its Euler angles).
"""

from __future__ import annotations

import eigenpy
import numpy as np


class SingularMatrixError(np.linalg.LinAlgError):
    """A linear system whose matrix is singular; the message names the matrix."""


def _singular(a: np.ndarray, what: str, how: str) -> SingularMatrixError:
    matrix = np.array2string(np.asarray(a), precision=6)
    return SingularMatrixError(f"{what} is singular ({how}); matrix:\n{matrix}")


def solve(a: np.ndarray, b: np.ndarray, what: str = "the matrix") -> np.ndarray:
    """x with a @ x = b, for a square `a` and a vector `b`; `what` names `a` in the error."""
    lu = eigenpy.FullPivLU(a)
    if not lu.isInvertible():
        raise _singular(a, what, f"Eigen's full-pivoting LU finds rank {lu.rank()}")
    return lu.solve(b)


def solve_spd(a: np.ndarray, b: np.ndarray, what: str = "the matrix") -> np.ndarray:
    """x with a @ x = b, for a symmetric positive definite `a`; `what` names `a`."""
    llt = eigenpy.LLT(a)
    if llt.info() != eigenpy.ComputationInfo.Success:
        raise _singular(a, what, "Eigen's Cholesky meets a pivot that is not positive")
    return llt.solve(b)
