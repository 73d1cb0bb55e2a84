"""The error of a linear system that cannot be solved: the CLIK's J_zeta J_zeta^T at a
kinematic singularity (eq. 16), the body-frame rate map at theta = +-pi/2 (eq. 31). The
raiser names the matrix and where it happened, instead of returning inf or NaN."""

from __future__ import annotations

import numpy as np


class SingularMatrixError(np.linalg.LinAlgError):
    """A linear system whose matrix is singular; the message names the matrix."""
