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

Neither raises: bad data (non-finite entries, a non-diagonal or non-positive P, shape
mismatch) or an SVD failure give status ``error`` with x = 0 and ``info["error"]``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import qpsolvers
from numba import njit

from ..errors import SettingError
from .base import Backend, StepSolution, Status, positive_diagonal

_OK, _BAD_DATA, _BAD_P, _BAD_BOX, _NOT_FINITE = 0, 1, 2, 3, 4
_MESSAGES = {
    _BAD_DATA: "non-finite entry in P, q, A or b",
    _BAD_P: "P must be diagonal with finite positive diagonal entries",
    _BAD_BOX: "NaN in the box bounds",
    _NOT_FINITE: "pseudo-inverse solution is not finite",
}


@njit(cache=True)
def _pjmi(P, q, A, b, lb, ub, rcond, clip, x, y, sinv, x0, rhs, out):  # pragma: no cover
    """x = x₀ + P^{-1/2} B⁺ (b − A x₀) (clipped to [lb, ub] if ``clip``),
    y = −U S⁻² Uᵀ (b − A x₀); out = [‖Ax − b‖∞, box violation]. Returns a code."""
    code = _pinv_solve(P, q, A, b, rcond, x, y, sinv, x0, rhs)
    if code != _OK:
        return code
    n = x.shape[0]
    m = A.shape[0]
    box = 0.0
    for i in range(n):
        if not math.isfinite(x[i]):
            return _NOT_FINITE
        lo = lb[i]
        hi = ub[i]
        if math.isnan(lo) or math.isnan(hi):
            return _BAD_BOX
        if clip:
            if x[i] < lo:
                x[i] = lo
            if x[i] > hi:
                x[i] = hi
        v = max(lo - x[i], x[i] - hi)
        if v > box:
            box = v
    eq = 0.0
    for k in range(m):
        s = -b[k]
        for i in range(n):
            s += A[k, i] * x[i]
        if abs(s) > eq:
            eq = abs(s)
    out[0] = eq
    out[1] = box
    return _OK


@njit(cache=True)
def _pinv_solve(P, q, A, b, rcond, x, y, sinv, x0, rhs):  # pragma: no cover - compiled
    """x = x₀ + P^{-1/2} B⁺ (b − A x₀), y = −U S⁻² Uᵀ (b − A x₀); returns a code."""
    n = P.shape[0]
    m = A.shape[0]
    if not positive_diagonal(P, sinv):
        return _BAD_P
    for i in range(n):
        if not math.isfinite(q[i]):
            return _BAD_DATA
        x0[i] = -q[i] / sinv[i]
        sinv[i] = 1.0 / math.sqrt(sinv[i])
    for k in range(m):
        if not math.isfinite(b[k]):
            return _BAD_DATA
        for i in range(n):
            if not math.isfinite(A[k, i]):
                return _BAD_DATA
    for i in range(n):
        x[i] = x0[i]
    for k in range(m):
        y[k] = 0.0
    if m == 0:
        return _OK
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
    return _OK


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
        n = 0
        try:
            if getattr(problem, "G", None) is not None:
                raise ValueError("inequality constraints G x <= h are not supported by this backend")
            P = np.ascontiguousarray(problem.P, dtype=np.float64)
            n = P.shape[0]
            if P.ndim != 2 or P.shape != (n, n):
                raise ValueError(f"P must be square, got shape {P.shape}")
            q = np.zeros(n) if problem.q is None else np.ascontiguousarray(problem.q, dtype=np.float64).reshape(-1)
            if problem.A is None:
                A, b = np.zeros((0, n)), np.zeros(0)
            else:
                A = np.ascontiguousarray(problem.A, dtype=np.float64)
                A = A.reshape(1, -1) if A.ndim == 1 else A
                b = np.ascontiguousarray(problem.b, dtype=np.float64).reshape(-1)
            m = A.shape[0]
            lb = np.full(n, -np.inf) if problem.lb is None else np.ascontiguousarray(problem.lb, dtype=np.float64).reshape(-1)
            ub = np.full(n, np.inf) if problem.ub is None else np.ascontiguousarray(problem.ub, dtype=np.float64).reshape(-1)
            if q.shape != (n,) or A.shape != (m, n) or b.shape != (m,) or lb.shape != (n,) or ub.shape != (n,):
                raise ValueError(f"inconsistent shapes: P {P.shape}, q {q.shape}, A {A.shape}, b {b.shape}, "
                                 f"lb {lb.shape}, ub {ub.shape}")
        except Exception as exc:  # noqa: BLE001 - bad input never crashes the loop
            return self._error(f"bad problem data: {exc}", n)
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
            return self._error(f"pjmi failed: {exc}", n)
        if code != _OK:
            return self._error(_MESSAGES[code], n, solve_ns)
        eq, box = float(out[0]), float(out[1])
        tol = self.check_tol
        ok = eq <= tol and box <= tol
        return StepSolution(
            x=x, status=Status.OPTIMAL if ok else Status.INACCURATE,
            y=None if self.clip else y, solve_ns=solve_ns, setup_ns=setup_ns,
            info={"eq_residual": eq, "box_violation": box},
        )

    def _error(self, message: str, n: int, solve_ns: int = 0) -> StepSolution:
        return StepSolution(x=np.zeros(max(int(n), 0)), status=Status.ERROR, solve_ns=solve_ns,
                            info={"error": message})


class PJMIClipBackend(PJMIBackend):
    """PJMI clipped to the box afterwards: x = clip(Ĵ⁺ẋ̂_r, lb, ub) (breaks the equality)."""

    name = "pjmi-clip"
    clip = True
