"""Semismooth Newton on the dual of the step QP (3.10): the equation A x(λ) = b.

For fixed λ the box-constrained minimisation of the Lagrangian separates per coordinate,

    x(λ) = clip(u(λ), lb, ub),     u(λ) = −P⁻¹(q + Aᵀλ),                        (D1)

and the concave piecewise-quadratic dual g(λ) has gradient ∇g(λ) = A x(λ) − b, the residual
the RNN (3.11a,b) integrates in continuous time. Newton's step solves

    M(λ) s = A x(λ) − b,   M(λ) = A_F P_F⁻¹ A_Fᵀ  (F = coordinates with lb < u_i < ub)   (D2)

(Cholesky of M + μI, μ = 1e-13·max diag M, one refinement step towards M⁻¹F), followed by an
exact line search along s: g on the ray is piecewise quadratic, its derivative piecewise
linear and decreasing with breakpoints where some u_i crosses a bound, so the maximiser is
found by walking the sorted breakpoints; a ray along which the derivative never reaches 0
proves the equality misses the box. At a solution, y = λ and z_box = P(u − x) satisfy
stationarity, the box and complementarity by construction.

The proximal variant maximises g(λ) − ‖λ − λc‖²/(2σ) (Newton matrix M + I/σ, never
singular): the proximal-point method on the dual for degenerate problems.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..check import residuals
from .workspace import (INFEASIBLE, NEWTON_BEST, NEWTON_BREAKS, NEWTON_F, NEWTON_L, NEWTON_M,
                        NEWTON_R, NEWTON_S, NEWTON_V, NEWTON_W, NOT_CONVERGED, PROX_CENTER,
                        SOLVED)


@njit(cache=True, error_model="numpy")
def clip(v, lo, hi):
    """min(max(v, lo), hi)."""
    if v <= lo:
        return lo
    if v >= hi:
        return hi
    return v


@njit(cache=True, error_model="numpy")
def primal(d, q, A, lb, ub, lam, x, u):
    """(D1): u ← −P⁻¹(q + Aᵀλ), x ← clip(u, lb, ub)."""
    m, n = A.shape
    for i in range(n):
        acc = q[i]
        for k in range(m):
            acc += A[k, i] * lam[k]
        u[i] = -acc / d[i]
        x[i] = clip(u[i], lb[i], ub[i])


@njit(cache=True, error_model="numpy")
def dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lamc, sinv, vec, mat):
    """Solve A x(λ) − b [− (λ − λc)·sinv] = 0 by (D2) with exact line search; λ in place.

    sinv = 1/σ > 0 selects the proximal dual (module docstring); scratch rows and slabs are
    indexed in place (a view per call would be reference-counted). Stops when the residual is
    ≤ tol, or at the rounding floor of x(λ) (large |λ|) once the residual stalls, at the
    best λ seen. On return x = x(λ), u = u(λ). Scratch: the NEWTON_* rows and slabs.
    Returns (code, iterations): SOLVED, INFEASIBLE (dual ray) or NOT_CONVERGED.
    """
    m, n = A.shape
    for k in range(m):
        vec[NEWTON_BEST, k] = lam[k]
    best = np.inf
    stall = 0
    rowabs = 0.0
    for k in range(m):
        acc = 0.0
        for i in range(n):
            acc += abs(A[k, i])
        if acc > rowabs:
            rowabs = acc
    it = 0
    while True:
        # (D1), and ux = the rounding scale of u
        ux = 0.0
        for i in range(n):
            acc = q[i]
            mag = abs(q[i])
            for k in range(m):
                t = A[k, i] * lam[k]
                acc += t
                mag += abs(t)
            ui = -acc / d[i]
            u[i] = ui
            x[i] = clip(ui, lb[i], ub[i])
            if mag / d[i] > ux:
                ux = mag / d[i]
        res = 0.0
        for k in range(m):
            acc = -b[k]
            for i in range(n):
                acc += A[k, i] * x[i]
            if sinv > 0.0:
                acc -= sinv * (lam[k] - lamc[k])
            vec[NEWTON_F, k] = acc
            if abs(acc) > res:
                res = abs(acc)
        if res <= tol:
            return SOLVED, it
        if res <= 8.0 * 2.2e-16 * rowabs * ux:
            if res < best:
                best = res
                for k in range(m):
                    vec[NEWTON_BEST, k] = lam[k]
                stall = 0
            else:
                stall += 1
            if stall >= 2 or it >= maxit:
                for k in range(m):
                    lam[k] = vec[NEWTON_BEST, k]
                primal(d, q, A, lb, ub, lam, x, u)
                return SOLVED, it
        if it >= maxit:
            return NOT_CONVERGED, it
        it += 1
        # M = A_F P_F⁻¹ A_Fᵀ + I/σ (lower triangle)
        for k in range(m):
            for j in range(m):
                mat[NEWTON_M, k, j] = 0.0
            mat[NEWTON_M, k, k] = sinv
        for i in range(n):
            if lb[i] < u[i] < ub[i]:
                di = 1.0 / d[i]
                for k in range(m):
                    aki = A[k, i] * di
                    if aki != 0.0:
                        for j in range(k + 1):
                            mat[NEWTON_M, k, j] += aki * A[j, i]
        maxdiag = 0.0
        for k in range(m):
            if mat[NEWTON_M, k, k] > maxdiag:
                maxdiag = mat[NEWTON_M, k, k]
        mu = 1e-13 * maxdiag if maxdiag > 0.0 else 1.0
        # Cholesky of M + μI
        for k in range(m):
            for j in range(k + 1):
                acc = mat[NEWTON_M, k, j] + (mu if k == j else 0.0)
                for h in range(j):
                    acc -= mat[NEWTON_L, k, h] * mat[NEWTON_L, j, h]
                if k == j:
                    if acc <= mu * 1e-3:
                        acc = mu
                    mat[NEWTON_L, k, k] = math.sqrt(acc)
                else:
                    mat[NEWTON_L, k, j] = acc / mat[NEWTON_L, j, j]
        # s = (M + μI)⁻¹ F, plus one refinement step towards M⁻¹F
        for k in range(m):
            vec[NEWTON_R, k] = vec[NEWTON_F, k]
            vec[NEWTON_S, k] = 0.0
        for rep in range(2):
            for k in range(m):
                acc = vec[NEWTON_R, k]
                for h in range(k):
                    acc -= mat[NEWTON_L, k, h] * vec[NEWTON_R, h]
                vec[NEWTON_R, k] = acc / mat[NEWTON_L, k, k]
            for k in range(m - 1, -1, -1):
                acc = vec[NEWTON_R, k]
                for h in range(k + 1, m):
                    acc -= mat[NEWTON_L, h, k] * vec[NEWTON_R, h]
                vec[NEWTON_R, k] = acc / mat[NEWTON_L, k, k]
            for k in range(m):
                vec[NEWTON_S, k] += vec[NEWTON_R, k]
            if rep == 0:
                # residual F − M s with the unregularised M (symmetric, lower stored)
                for k in range(m):
                    acc = vec[NEWTON_F, k]
                    for j in range(m):
                        mkj = mat[NEWTON_M, k, j] if j <= k else mat[NEWTON_M, j, k]
                        acc -= mkj * vec[NEWTON_S, j]
                    vec[NEWTON_R, k] = acc
        # exact line search on φ(t) = g(λ + t s) [− ‖λ + t s − λc‖²/(2σ)]:
        # φ'(t) = wᵀx(t) − sᵀb [− (sᵀ(λ − λc) + t‖s‖²)/σ],  u(t) = u − t v
        sb = 0.0
        dp0 = 0.0
        ss = 0.0
        for k in range(m):
            sb += vec[NEWTON_S, k] * b[k]
            dp0 += vec[NEWTON_S, k] * vec[NEWTON_F, k]
            ss += vec[NEWTON_S, k] * vec[NEWTON_S, k]
            if sinv > 0.0:
                sb += sinv * vec[NEWTON_S, k] * (lam[k] - lamc[k])
        ss *= sinv
        if not dp0 > 0.0:
            return NOT_CONVERGED, it
        nb = 0
        for i in range(n):
            acc = 0.0
            for k in range(m):
                acc += A[k, i] * vec[NEWTON_S, k]
            vec[NEWTON_W, i] = acc
            vi = acc / d[i]
            vec[NEWTON_V, i] = vi
            if vi != 0.0:
                t1 = (u[i] - lb[i]) / vi
                if t1 > 0.0 and t1 < np.inf:
                    vec[NEWTON_BREAKS, nb] = t1
                    nb += 1
                t2 = (u[i] - ub[i]) / vi
                if t2 > 0.0 and t2 < np.inf:
                    vec[NEWTON_BREAKS, nb] = t2
                    nb += 1
        for j in range(1, nb):  # insertion sort
            key = vec[NEWTON_BREAKS, j]
            h = j - 1
            while h >= 0 and vec[NEWTON_BREAKS, h] > key:
                vec[NEWTON_BREAKS, h + 1] = vec[NEWTON_BREAKS, h]
                h -= 1
            vec[NEWTON_BREAKS, h + 1] = key
        tprev = 0.0
        dpprev = dp0
        tstar = -1.0
        for j in range(nb):
            t = vec[NEWTON_BREAKS, j]
            if t <= tprev:
                continue
            dp = -sb - t * ss
            for i in range(n):
                dp += vec[NEWTON_W, i] * clip(u[i] - t * vec[NEWTON_V, i], lb[i], ub[i])
            if dp <= 0.0:
                tstar = tprev + dpprev * ((t - tprev) / (dpprev - dp))
                break
            tprev = t
            dpprev = dp
        if tstar < 0.0:
            tt = 2.0 * tprev + 1.0
            slope = ss
            for i in range(n):
                ut = u[i] - tt * vec[NEWTON_V, i]
                if lb[i] < ut < ub[i]:
                    slope += vec[NEWTON_W, i] * vec[NEWTON_V, i]
            if not slope > 0.0:
                return INFEASIBLE, it
            tstar = tprev + dpprev / slope
        for k in range(m):
            lam[k] += tstar * vec[NEWTON_S, k]


#: the same kernel inlined into its caller: the hot path of :func:`.step.solve_step` (a call
#: with fifteen array arguments passes and reference-counts each of them)
dual_newton_inlined = njit(cache=True, error_model="numpy", inline="always")(dual_newton.py_func)


@njit(cache=True, error_model="numpy")
def prox_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, sinv_rel, maxouter, vec, mat):
    """The proximal-point method on the dual (augmented Lagrangian), each step by
    :func:`dual_newton` with sinv = sinv_rel·max diag(A P⁻¹ Aᵀ); λ in place.

    For degenerate feasible problems (b on the boundary of A·box), where the plain Newton
    matrix is singular at the solution. Returns (SOLVED | NOT_CONVERGED, iterations).
    """
    m, n = A.shape
    lamc = vec[PROX_CENTER]
    maxdiag = 0.0
    for k in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[k, i] * A[k, i] / d[i]
        maxdiag = max(maxdiag, acc)
    sinv = sinv_rel * maxdiag if maxdiag > 0.0 else sinv_rel
    for k in range(m):
        lamc[k] = lam[k]
    total = 0
    for outer in range(maxouter):
        code, it = dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, 0.1 * tol, lamc, sinv,
                               vec, mat)
        total += it
        if residuals(A, b, lb, ub, x)[0] <= tol:
            return SOLVED, total
        for k in range(m):
            lamc[k] = lam[k]
    return NOT_CONVERGED, total
