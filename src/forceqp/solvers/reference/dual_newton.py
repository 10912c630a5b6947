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

    sinv = 1/σ > 0 selects the proximal dual (module docstring). Stops when the residual is
    ≤ tol, or at the rounding floor of x(λ) (large |λ|) once the residual stalls, at the
    best λ seen. On return x = x(λ), u = u(λ). Scratch: the NEWTON_* rows and slabs.
    Returns (code, iterations): SOLVED, INFEASIBLE (dual ray) or NOT_CONVERGED.
    """
    m, n = A.shape
    F = vec[NEWTON_F]
    s = vec[NEWTON_S]
    r2 = vec[NEWTON_R]
    best_lam = vec[NEWTON_BEST]
    w = vec[NEWTON_W]
    v = vec[NEWTON_V]
    brk = vec[NEWTON_BREAKS]
    M = mat[NEWTON_M]
    L = mat[NEWTON_L]
    for k in range(m):
        best_lam[k] = lam[k]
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
            F[k] = acc
            if abs(acc) > res:
                res = abs(acc)
        if res <= tol:
            return SOLVED, it
        if res <= 8.0 * 2.2e-16 * rowabs * ux:
            if res < best:
                best = res
                for k in range(m):
                    best_lam[k] = lam[k]
                stall = 0
            else:
                stall += 1
            if stall >= 2 or it >= maxit:
                for k in range(m):
                    lam[k] = best_lam[k]
                primal(d, q, A, lb, ub, lam, x, u)
                return SOLVED, it
        if it >= maxit:
            return NOT_CONVERGED, it
        it += 1
        # M = A_F P_F⁻¹ A_Fᵀ + I/σ (lower triangle)
        for k in range(m):
            for j in range(m):
                M[k, j] = 0.0
            M[k, k] = sinv
        for i in range(n):
            if lb[i] < u[i] < ub[i]:
                di = 1.0 / d[i]
                for k in range(m):
                    aki = A[k, i] * di
                    if aki != 0.0:
                        for j in range(k + 1):
                            M[k, j] += aki * A[j, i]
        maxdiag = 0.0
        for k in range(m):
            if M[k, k] > maxdiag:
                maxdiag = M[k, k]
        mu = 1e-13 * maxdiag if maxdiag > 0.0 else 1.0
        # Cholesky of M + μI
        for k in range(m):
            for j in range(k + 1):
                acc = M[k, j] + (mu if k == j else 0.0)
                for h in range(j):
                    acc -= L[k, h] * L[j, h]
                if k == j:
                    if acc <= mu * 1e-3:
                        acc = mu
                    L[k, k] = math.sqrt(acc)
                else:
                    L[k, j] = acc / L[j, j]
        # s = (M + μI)⁻¹ F, plus one refinement step towards M⁻¹F
        for k in range(m):
            r2[k] = F[k]
            s[k] = 0.0
        for rep in range(2):
            for k in range(m):
                acc = r2[k]
                for h in range(k):
                    acc -= L[k, h] * r2[h]
                r2[k] = acc / L[k, k]
            for k in range(m - 1, -1, -1):
                acc = r2[k]
                for h in range(k + 1, m):
                    acc -= L[h, k] * r2[h]
                r2[k] = acc / L[k, k]
            for k in range(m):
                s[k] += r2[k]
            if rep == 0:
                # residual F − M s with the unregularised M (symmetric, lower stored)
                for k in range(m):
                    acc = F[k]
                    for j in range(m):
                        mkj = M[k, j] if j <= k else M[j, k]
                        acc -= mkj * s[j]
                    r2[k] = acc
        # exact line search on φ(t) = g(λ + t s) [− ‖λ + t s − λc‖²/(2σ)]:
        # φ'(t) = wᵀx(t) − sᵀb [− (sᵀ(λ − λc) + t‖s‖²)/σ],  u(t) = u − t v
        sb = 0.0
        dp0 = 0.0
        ss = 0.0
        for k in range(m):
            sb += s[k] * b[k]
            dp0 += s[k] * F[k]
            ss += s[k] * s[k]
            if sinv > 0.0:
                sb += sinv * s[k] * (lam[k] - lamc[k])
        ss *= sinv
        if not dp0 > 0.0:
            return NOT_CONVERGED, it
        nb = 0
        for i in range(n):
            acc = 0.0
            for k in range(m):
                acc += A[k, i] * s[k]
            w[i] = acc
            vi = acc / d[i]
            v[i] = vi
            if vi != 0.0:
                t1 = (u[i] - lb[i]) / vi
                if t1 > 0.0 and t1 < np.inf:
                    brk[nb] = t1
                    nb += 1
                t2 = (u[i] - ub[i]) / vi
                if t2 > 0.0 and t2 < np.inf:
                    brk[nb] = t2
                    nb += 1
        for j in range(1, nb):  # insertion sort
            key = brk[j]
            h = j - 1
            while h >= 0 and brk[h] > key:
                brk[h + 1] = brk[h]
                h -= 1
            brk[h + 1] = key
        tprev = 0.0
        dpprev = dp0
        tstar = -1.0
        for j in range(nb):
            t = brk[j]
            if t <= tprev:
                continue
            dp = -sb - t * ss
            for i in range(n):
                dp += w[i] * clip(u[i] - t * v[i], lb[i], ub[i])
            if dp <= 0.0:
                tstar = tprev + dpprev * ((t - tprev) / (dpprev - dp))
                break
            tprev = t
            dpprev = dp
        if tstar < 0.0:
            tt = 2.0 * tprev + 1.0
            slope = ss
            for i in range(n):
                ut = u[i] - tt * v[i]
                if lb[i] < ut < ub[i]:
                    slope += w[i] * v[i]
            if not slope > 0.0:
                return INFEASIBLE, it
            tstar = tprev + dpprev / slope
        for k in range(m):
            lam[k] += tstar * s[k]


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
