"""The chapter's baseline (§3.4.2): the pseudo-inverse Jacobian method (PJMI).

    ω = Ĵ⁺ ẋ̂_r                                                        (§3.4.2)

the minimum-norm solution of the equality (3.10b), the joint-velocity box (3.10d) ignored.
For the general step problem ``min ½ xᵀPx + qᵀx  s.t.  Ax = b`` with P = diag(p), p > 0,
this is the equality-constrained optimum, the P-weighted minimum-norm solution around the
unconstrained minimiser x₀ = −P⁻¹q:

    x = x₀ + P^{-1/2} B⁺ (b − A x₀),      B = A P^{-1/2}

(for P = 2I, q = 0 this is Ĵ⁺b; the scale of P cancels, so D^{-1/2}(AD^{-1/2})⁺b with D = P/2
is the same vector). B⁺ comes from the SVD B = U S Vᵀ with singular values
s_i ≤ ``rcond``·s_max (default 1e-12) treated as zero — numpy.linalg.pinv's rule with a
slightly larger cut-off (numpy uses 1e-15), so a rank-deficient Ĵ (a zero row, two equal rows)
gives the least-squares minimum-norm answer instead of round-off noise amplified by 1e15.
Near a singularity the pseudo-inverse is legitimately large: that is the finding the chapter
shows (PJMI breaks the joint limits), so nothing else is damped.

The equality multipliers of that equality-only QP (``P x + q + Aᵀ y = 0``) are
y = −U S⁻² Uᵀ (b − A x₀) (returned as ``y``; no box multipliers).

Backends (both ``is_qp_solver = False``; the loop applies them as they are):

- ``pjmi`` (:class:`PJMIBackend`): the formula above. Status ``optimal`` when the box is
  satisfied and ‖Ax − b‖∞ ≤ check_tol (then x is also the optimum of (3.10)), else
  ``inaccurate`` — the box is ignored, and the status reports the violation honestly
  (``info["box_violation"]``, ``info["eq_residual"]``).
- ``pjmi-clip`` (:class:`PJMIClipBackend`): the same, then clipped to [lb, ub]. The box holds by
  construction; clipping breaks the equality, so the status is ``optimal`` only when the
  clipped x still satisfies Ax = b to check_tol.

Neither raises: a problem that breaks the step-problem contract
(:func:`forceqp.solvers.check.check_step_problem`: types, shapes, a non-diagonal or
non-positive P, non-finite data, NaN bounds, lb > ub) or an SVD failure gives status ``error``
with x = 0 and ``info["error"]`` (:func:`~forceqp.solvers.check.invalid_problem`).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import qpsolvers
from numba import njit

from ..errors import SettingError
from .base import Backend, StepSolution, Status
from .check import VALUE_MESSAGES, invalid_problem, residuals, structure_defect, value_defect

#: Kernel outcome beyond check.value_defect's codes (1..5), and the messages of all errors.
_NOT_FINITE = 16
_DENSE_P = 17
_ERRORS: dict[int, str] = {code: msg for code, msg in enumerate(VALUE_MESSAGES) if msg}
_ERRORS[_NOT_FINITE] = "pseudo-inverse solution is not finite"
_ERRORS[_DENSE_P] = "pjmi: a non-diagonal P is not supported yet"


@njit(cache=True)
def _pjmi(P, q, A, b, lb, ub, rcond, clip, x, y, sinv, x0, rhs, out):  # pragma: no cover
    """The value check of the step problem, then x = x₀ + P^{-1/2} B⁺ (b − A x₀) (clipped to
    [lb, ub] if ``clip``), y = −U S⁻² Uᵀ (b − A x₀); out = [‖Ax − b‖∞, box violation].
    Returns 0, a value defect (1..5) or _NOT_FINITE."""
    code = value_defect(P, q, A, b, lb, ub)
    if code != 0:
        return code
    n = x.shape[0]
    for i in range(n):
        for j in range(n):
            if i != j and P[i, j] != 0.0:
                return _DENSE_P
    _pinv_solve(P, q, A, b, rcond, x, y, sinv, x0, rhs)
    for i in range(n):
        if not math.isfinite(x[i]):
            return _NOT_FINITE
        if clip:
            if x[i] < lb[i]:
                x[i] = lb[i]
            if x[i] > ub[i]:
                x[i] = ub[i]
    out[0], out[1] = residuals(A, b, lb, ub, x)
    return 0


@njit(cache=True)
def _pinv_solve(P, q, A, b, rcond, x, y, sinv, x0, rhs):  # pragma: no cover - compiled
    """x = x₀ + P^{-1/2} B⁺ (b − A x₀), y = −U S⁻² Uᵀ (b − A x₀) (sinv = diag(P)^{-1/2},
    x₀ = −P⁻¹q, rhs = b − A x₀: work vectors)."""
    n = P.shape[0]
    m = A.shape[0]
    for i in range(n):
        x0[i] = -q[i] / P[i, i]
        sinv[i] = 1.0 / math.sqrt(P[i, i])
    for i in range(n):
        x[i] = x0[i]
    for k in range(m):
        y[k] = 0.0
    if m == 0:
        return
    B = np.empty((m, n))
    for k in range(m):
        s = b[k]
        for i in range(n):
            B[k, i] = A[k, i] * sinv[i]
            s -= A[k, i] * x0[i]
        rhs[k] = s
    U, S, Vt = np.linalg.svd(B, full_matrices=False)
    r = S.shape[0]
    smax = S[0] if r > 0 else 0.0
    cut = rcond * smax
    for j in range(r):
        if S[j] > cut and S[j] > 0.0:
            c = 0.0
            for k in range(m):
                c += U[k, j] * rhs[k]
            c /= S[j]
            for i in range(n):
                x[i] += sinv[i] * Vt[j, i] * c
            c /= S[j]
            for k in range(m):
                y[k] -= U[k, j] * c


class PJMIBackend(Backend):
    """ω = Ĵ⁺ẋ̂_r (weighted minimum-norm solution of Ax = b, box ignored); see the module doc.

    Settings: ``rcond`` (1e-12): relative singular-value cut-off of the pseudo-inverse.
    """

    name = "pjmi"
    is_qp_solver = False
    SETTINGS = {"rcond": 1e-12}
    clip: bool = False

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        rc = self.settings["rcond"]
        if not (rc >= 0.0 and rc < 1.0):
            raise SettingError(f"setting 'rcond' of solver '{self.name}' must be in [0, 1), got {rc!r}")
        self._rcond = float(rc)
        self._shape = (-1, -1)

    def _allocate(self, n: int, m: int) -> None:
        self._shape = (n, m)
        self._sinv = np.zeros(n)
        self._x0 = np.zeros(n)
        self._rhs = np.zeros(m)
        self._out = np.zeros(2)

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """The pseudo-inverse solution (clipped for ``pjmi-clip``), with an honest status."""
        t0 = time.perf_counter_ns()
        defect = structure_defect(problem)
        if defect is not None:
            return invalid_problem(problem, defect)
        P, q, A, b, lb, ub = problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub
        m, n = A.shape
        setup_ns = 0
        if self._shape != (n, m):
            self._allocate(n, m)
            try:  # compile / load the kernel outside the timed call
                _pjmi(P, q, A, b, lb, ub, self._rcond, self.clip, np.empty(n), np.empty(m),
                      self._sinv, self._x0, self._rhs, self._out)
            except Exception:  # noqa: BLE001 - reported by the timed call below
                pass
            setup_ns = time.perf_counter_ns() - t0
        x = np.empty(n)
        y = np.empty(m)
        out = self._out
        try:
            t1 = time.perf_counter_ns()
            code = _pjmi(P, q, A, b, lb, ub, self._rcond, self.clip, x, y, self._sinv, self._x0,
                         self._rhs, out)
            solve_ns = time.perf_counter_ns() - t1
        except Exception as exc:  # noqa: BLE001 - e.g. SVD did not converge
            return invalid_problem(problem, f"pjmi failed: {exc}")
        if code != 0:
            return invalid_problem(problem, _ERRORS[code])
        eq, box = float(out[0]), float(out[1])
        tol = self.check_tol
        ok = eq <= tol and box <= tol
        return StepSolution(
            x=x, status=Status.OPTIMAL if ok else Status.INACCURATE,
            y=None if self.clip else y, solve_ns=solve_ns, setup_ns=setup_ns,
            info={"eq_residual": eq, "box_violation": box},
        )


class PJMIClipBackend(PJMIBackend):
    """PJMI clipped to the box afterwards: x = clip(Ĵ⁺ẋ̂_r, lb, ub) (breaks the equality)."""

    name = "pjmi-clip"
    clip = True
