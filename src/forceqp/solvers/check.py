"""The one check of the step problem at the solver boundary, and the one residual function.

Every backend calls :func:`check_step_problem` first and answers a problem it rejects with
:func:`invalid_problem` (status ``error``, x = 0, ``info["error"]`` the reason) — never
``optimal``, never an exception from inside a solver. The contract is the step problem (3.10)
as :mod:`forceqp.problem` builds it:

    min ½ xᵀPx + qᵀx   s.t.   A x = b,   lb ≤ x ≤ ub,

- P, q, A, b, lb, ub are float64 numpy arrays of shapes (n, n), (n,), (m, n), (m,), (n,),
  (n,) with m ≥ 0, n ≥ 1; there are no inequality rows (G, h are None);
- P is symmetric with finite entries and a positive diagonal (P = 2I, or diag(2I, 2ρI) when
  relaxed; a dense P for the general objective: positive definiteness is the backend's check);
- q, A, b are finite; lb and ub have no NaN (±inf is allowed), and lb ≤ ub entrywise
  (any gap, however small, is rejected, and so are lb = +inf and ub = −inf: an empty box is bad
  input, not an infeasible QP).

The structural part (types, shapes) is plain Python; the value part is one compiled pass,
:func:`value_defect`, that compiled backends call from inside their own kernels.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import qpsolvers
from numba import njit

from .base import Status, StepSolution

#: value_defect codes → messages (0: none)
VALUE_MESSAGES = (
    None,
    "P must be diagonal with finite positive entries",
    "q has non-finite entries",
    "A or b has non-finite entries",
    "lb or ub has NaN entries",
    "lb > ub (or lb = +inf, ub = -inf): the box is empty",
)

_ND = np.ndarray
_F64 = np.dtype(np.float64)


@njit(cache=True)
def value_defect(P, q, A, b, lb, ub) -> int:
    """0 when the values satisfy the contract, else the index of the first defect in
    :data:`VALUE_MESSAGES` (P not symmetric with a positive diagonal, q, A/b non-finite, NaN bounds, lb > ub)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            v = P[i, j]
            if i == j:
                if not (v > 0.0 and v < np.inf):
                    return 1
            elif not (v == P[j, i] and abs(v) < np.inf):
                return 1
    for i in range(n):
        if not np.isfinite(q[i]):
            return 2
    for r in range(A.shape[0]):
        if not np.isfinite(b[r]):
            return 3
        for c in range(n):
            if not np.isfinite(A[r, c]):
                return 3
    for i in range(n):
        if np.isnan(lb[i]) or np.isnan(ub[i]):
            return 4
    for i in range(n):
        if lb[i] > ub[i] or lb[i] == np.inf or ub[i] == -np.inf:
            return 5
    return 0


def _well_formed(P, q, A, b, lb, ub, G, h) -> bool:
    """The fast path of :func:`structure_defect`: True exactly when it would return None for
    these arrays (checked without building any message; the loop's problem takes this path)."""
    _T = _ND
    if not (type(P) is _T and type(q) is _T and type(A) is _T and type(b) is _T and type(lb) is _T
            and type(ub) is _T and G is None and h is None):
        return False
    if not (P.dtype == _F64 and q.dtype == _F64 and A.dtype == _F64 and b.dtype == _F64
            and lb.dtype == _F64 and ub.dtype == _F64):
        return False
    qs = q.shape
    if len(qs) != 1 or qs[0] == 0:
        return False
    n = qs[0]
    As = A.shape
    return (P.shape == (n, n) and len(As) == 2 and As[1] == n and b.shape == (As[0],)
            and lb.shape == qs and ub.shape == qs)


def structure_defect(problem: qpsolvers.Problem) -> str | None:
    """The reason the problem's arrays do not have the step problem's types and shapes, or None."""
    P, q, A, b, lb, ub = problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub
    if _well_formed(P, q, A, b, lb, ub, getattr(problem, "G", None), getattr(problem, "h", None)):
        return None
    for name, v in (("P", P), ("q", q), ("A", A), ("b", b), ("lb", lb), ("ub", ub)):
        if type(v) is not _ND or v.dtype != _F64:
            got = "None" if v is None else f"{type(v).__name__} {getattr(v, 'dtype', '')}".strip()
            return f"{name} must be a float64 numpy array, got {got}"
    if getattr(problem, "G", None) is not None or getattr(problem, "h", None) is not None:
        return "inequality rows G x ≤ h are not part of the step problem (3.10)"
    if q.ndim != 1 or q.shape[0] == 0:
        return f"q must be a non-empty vector, got shape {q.shape}"
    n = q.shape[0]
    if P.shape != (n, n):
        return f"P has shape {P.shape}, expected ({n}, {n})"
    if A.ndim != 2 or A.shape[1] != n:
        return f"A has shape {A.shape}, expected (m, {n})"
    if b.shape != (A.shape[0],):
        return f"b has shape {b.shape}, expected ({A.shape[0]},)"
    if lb.shape != (n,) or ub.shape != (n,):
        return f"lb/ub have shapes {lb.shape}/{ub.shape}, expected ({n},)"
    return None


def check_step_problem(problem: qpsolvers.Problem) -> str | None:
    """The reason ``problem`` breaks the step-problem contract (module docstring), or None."""
    msg = structure_defect(problem)
    if msg is not None:
        return msg
    return VALUE_MESSAGES[value_defect(problem.P, problem.q, problem.A, problem.b,
                                       problem.lb, problem.ub)]


def invalid_problem(problem: qpsolvers.Problem, message: str, **info: Any) -> StepSolution:
    """The one answer to a rejected problem: status ``error``, x = 0 of the best-known size,
    ``info["error"] = message``."""
    q = getattr(problem, "q", None)
    n = int(q.shape[0]) if type(q) is _ND and q.ndim == 1 else 0
    info["error"] = message
    return StepSolution(x=np.zeros(n), status=Status.ERROR, info=info)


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
    box = 0.0
    for i in range(x.shape[0]):
        box = max(box, lb[i] - x[i], x[i] - ub[i])
    return eq, box
