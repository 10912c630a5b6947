"""One control step of the reference backend, compiled: the order in which the stages run.

0. The previous step was infeasible (and warm starts are on): stage 1 first, from the
   previous working set (infeasible steps come in runs with a slowly moving working set);
   ‖A x₁ − b‖∞ > feas_tol → ``infeasible``, the compromise is returned, no Newton needed.
1. Dual Newton (:mod:`.dual_newton`) from the previous λ (warm) or 0; ``optimal`` when the
   certificate holds (:func:`.certificate.certified`).
2. Otherwise stage 1 of the compromise decides (unless 0. did): ‖A x₁ − b‖∞ > feas_tol →
   ``infeasible``, the compromise (stage 2 from x₁) is returned.
3. Feasible (or stage 1 undecided): Newton cold from λ = 0 (if 1. was warm), then the
   proximal variant; last resort the compromise, ``optimal`` only if it passes the
   certificate of the original problem, else ``inaccurate``.

Whatever the previous problem was, ``optimal`` is only returned with the certificate of this
problem; a warm start that fails is retried cold.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..check import residuals, value_defect
from .certificate import certified, kkt_residuals
from .dual_newton import dual_newton, dual_newton_inlined, prox_newton
from .least_squares import bvls, stage2
from .workspace import (AFTER_INFEASIBLE, CERT_TOL, CHECK_TOL, DEFECT, DIAG, FALLBACK,
                        FEAS_TOL, INFEASIBLE, INVALID, ITERATIONS, KKT, KKT_PARTS, LAM,
                        MATRICES, MAX_ITER, N_INT, NOT_CONVERGED, PATTERN, PRIMAL_U, RECORD,
                        SOLVED, STAGE1_RESIDUAL, STAGE1_X, TOL, VECTORS, WARM_START, X, Y, Z)

#: the one value check of :mod:`forceqp.solvers.check` (its own code), inlined into this
#: kernel: the hot path then passes no arrays across a call boundary for it
_value_defect = njit(cache=True, inline="always")(value_defect.py_func)


@njit(cache=True, error_model="numpy", inline="always")
def _answer(d, q, A, b, lb, ub, lam, x, u, y, z, vec, r, b_norm):
    """y ← λ, z ← P(u − x); the certificate into vec[KKT_PARTS] and r[KKT]; True if
    certified."""
    m, n = A.shape
    for k in range(m):
        y[k] = lam[k]
    for i in range(n):
        z[i] = d[i] * (u[i] - x[i])
    parts = vec[KKT_PARTS]
    worst, dual_floor, primal_floor = kkt_residuals(d, q, A, b, lb, ub, x, y, z, parts)
    r[KKT] = worst
    return certified(parts, dual_floor, primal_floor, r[CERT_TOL], b_norm, r[CHECK_TOL])


@njit(cache=True, error_model="numpy")
def solve_step(P, q, A, b, lb, ub, work):
    """One step (module docstring) on the workspace array ``work`` (:mod:`forceqp.solvers.reference.workspace`) with
    the settings of its record row; the answer in vec[X], vec[Y], vec[Z], the report in the
    record. Returns SOLVED (optimal), INFEASIBLE, NOT_CONVERGED (inaccurate) or INVALID
    (record DEFECT: the code of :func:`forceqp.solvers.check.value_defect`)."""
    vec = work[VECTORS]
    mat = work[MATRICES:]
    r = vec[RECORD]
    m, n = A.shape
    x = vec[X]
    y = vec[Y]
    z = vec[Z]
    r[ITERATIONS] = 0.0
    r[STAGE1_RESIDUAL] = 0.0
    r[KKT] = 0.0
    r[FALLBACK] = 0.0
    defect = _value_defect(P, q, A, b, lb, ub)
    r[DEFECT] = defect
    if defect != 0:
        for i in range(n):
            x[i] = 0.0
            z[i] = 0.0
        for k in range(m):
            y[k] = 0.0
        r[AFTER_INFEASIBLE] = 0.0
        return INVALID
    lam = vec[LAM]
    d = vec[DIAG]
    u = vec[PRIMAL_U]
    maxit = int(r[MAX_ITER])
    warm = r[WARM_START] != 0.0
    for i in range(n):
        d[i] = P[i, i]
    bn = 0.0
    for k in range(m):
        bn = max(bn, abs(b[k]))
    tol = r[TOL] * (1.0 + bn)
    if not warm:
        for k in range(m):
            lam[k] = 0.0
        r[AFTER_INFEASIBLE] = 0.0
    it = 0
    it1 = 0
    r1 = 0.0
    have1 = False
    if r[AFTER_INFEASIBLE] != 0.0:
        x1 = vec[STAGE1_X]
        pat = vec[PATTERN]
        iw = np.empty((N_INT, n), dtype=np.int64)
        it1 = bvls(A, b, lb, ub, x1, 20 * n + 50, pat, True, vec, mat, iw)
        it += max(it1, 0)
        r1 = residuals(A, b, lb, ub, x1)[0]
        have1 = it1 >= 0
        if have1 and r1 > r[FEAS_TOL]:
            code, it2, r1, it1 = stage2(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, it1, pat,
                                        vec, mat, iw)
            for k in range(m):
                y[k] = lam[k]
            r[KKT] = kkt_residuals(d, q, A, b, lb, ub, x, y, z, vec[KKT_PARTS])[0]
            _report(r, it + it2, r1, True, lam, m)
            return INFEASIBLE
        r[AFTER_INFEASIBLE] = 0.0
    code, itn = dual_newton_inlined(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lam, 0.0, vec, mat)
    it += itn
    if code == SOLVED and _answer(d, q, A, b, lb, ub, lam, x, u, y, z, vec, r, bn):
        _report(r, it, r1, False, lam, m)
        return SOLVED
    x1 = vec[STAGE1_X]
    pat = vec[PATTERN]
    iw = np.empty((N_INT, n), dtype=np.int64)
    if not have1:
        it1 = bvls(A, b, lb, ub, x1, 20 * n + 50, pat, False, vec, mat, iw)
        it += max(it1, 0)
        r1 = residuals(A, b, lb, ub, x1)[0]
    if r1 <= r[FEAS_TOL] or it1 < 0:
        # feasible (or undecided): retry cold, then the proximal variant
        for attempt in range(2):
            if attempt == 0 and not warm:
                continue
            for k in range(m):
                lam[k] = 0.0
            if attempt == 0:
                code, it2 = dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lam, 0.0,
                                        vec, mat)
            else:
                code, it2 = prox_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, 1e-10, 20,
                                        vec, mat)
            it += it2
            if code == SOLVED and _answer(d, q, A, b, lb, ub, lam, x, u, y, z, vec, r, bn):
                _report(r, it, r1, True, lam, m)
                return SOLVED
    code, it2, r1, it1 = stage2(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, it1, pat, vec, mat,
                                iw)
    it += it2
    for k in range(m):
        y[k] = lam[k]
    parts = vec[KKT_PARTS]
    worst, dual_floor, primal_floor = kkt_residuals(d, q, A, b, lb, ub, x, y, z, parts)
    r[KKT] = worst
    status = NOT_CONVERGED
    if r1 > r[FEAS_TOL] and it1 >= 0:
        status = INFEASIBLE
        r[AFTER_INFEASIBLE] = 1.0 if warm else 0.0
    elif certified(parts, dual_floor, primal_floor, r[CERT_TOL], bn, r[CHECK_TOL]):
        status = SOLVED
    _report(r, it, r1, True, lam, m)
    return status


@njit(cache=True, error_model="numpy", inline="always")
def _report(r, iterations, r1, fallback, lam, m):
    """The report fields of the record row r; after the least-squares stage a non-finite λ is
    not kept as the next warm start."""
    r[ITERATIONS] = iterations
    r[STAGE1_RESIDUAL] = r1
    r[FALLBACK] = 1.0 if fallback else 0.0
    if fallback:
        for k in range(m):
            if not abs(lam[k]) < np.inf:
                for j in range(m):
                    lam[j] = 0.0
                break
