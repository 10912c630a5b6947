"""The one residual function of the step problem, compiled (numba) and allocation-free.

    eq  = ‖A x − b‖∞,        box = max(0, lb − x, x − ub)∞

:func:`residuals` is what every backend's answer is judged by (:func:`.output.judge`, the
reference's and the RNN's kernels through :mod:`.check`, which re-exports it);
:func:`.base.eq_residual` and :func:`.base.box_violation` are its problem-level forms.
:func:`box_gap` is the box part alone (also usable for any box: joint angles, velocities).
This module imports nothing from the package, so :mod:`forceqp.solvers.base` and :mod:`forceqp.solvers.check` can both use it.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def box_gap(lb: np.ndarray, ub: np.ndarray, x: np.ndarray) -> float:
    """max(0, lb − x, x − ub)∞ (no finiteness check: :func:`residuals` makes that)."""
    box = 0.0
    for i in range(x.shape[0]):
        box = max(box, lb[i] - x[i], x[i] - ub[i])
    return box


@njit(cache=True)
def residuals(A: np.ndarray, b: np.ndarray, lb: np.ndarray, ub: np.ndarray, x: np.ndarray):
    """(‖A x − b‖∞, max(0, lb − x, x − ub)∞) in one pass; (inf, inf) when x is not finite."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return np.inf, np.inf
    eq = 0.0
    for r in range(A.shape[0]):
        acc = -b[r]
        for c in range(A.shape[1]):
            acc += A[r, c] * x[c]
        eq = max(eq, abs(acc))
    return eq, box_gap(lb, ub, x)
