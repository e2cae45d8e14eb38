"""scipy's multistart: `scipy.optimize.root` from every start, the loop a scipy user writes.

NumPy and scipy only, no JAX: `bench_time_to_answer.py` times it as a fresh process, whose
start-up must be scipy's, not JAX's. `_methods.py` runs the same loop in its comparisons.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import root

# Tight enough that a converged run meets the verification threshold (||F|| <= 1e-10), as a
# user aiming at that threshold would set it.
SCIPY_TOL = 1e-12


def root_all(residual, a, anchors, method: str) -> tuple[np.ndarray, int]:
    """`root(residual, x0, args=(a,), method=method, tol=SCIPY_TOL)` from every row `x0` of
    `anchors` (no Jacobian: scipy's finite differences).

    **Returns:** `(end points, how many starts raised)`; the end point of a start that
    raised is NaN.
    """
    anchors = np.asarray(anchors, dtype=np.float64)
    ws = np.full_like(anchors, np.nan)
    failures = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # overflow in cos/sin far from the box, etc.
        with np.errstate(all="ignore"):
            for i, x0 in enumerate(anchors):
                try:
                    ws[i] = root(residual, x0, args=(a,), method=method, tol=SCIPY_TOL).x
                except (ValueError, FloatingPointError, np.linalg.LinAlgError):
                    failures += 1
    return ws, failures
