"""The ``reference`` backend: an exact solver of the step QP (3.10), built for its structure.

The step problem (see :mod:`forceqp.problem`) is

    min ½ xᵀ P x + qᵀ x   s.t.   A x = b,   lb ≤ x ≤ ub                       (3.10)

with P = diag(d), d > 0 (2I, or diag(2I, 2ρI) for the relaxed variant), A of m ≤ 6 rows
(possibly rank deficient) and a box that may be infinite per entry. Its Lagrangian dual has
only m variables (the chapter's λ, cf. the Lagrangian of §3.3.2): for fixed λ the box-
constrained inner minimisation separates per coordinate,

    x(λ) = clip(u(λ), lb, ub),     u(λ) = −P⁻¹(q + Aᵀλ),                        (D1)

and the concave, piecewise-quadratic dual g(λ) = min_{lb≤x≤ub} L(x, λ) has gradient
∇g(λ) = A x(λ) − b. So λ* solves the monotone piecewise-linear equation A x(λ) = b, the
equation the RNN (3.11a,b) integrates in continuous time. This module solves it by a
semismooth Newton method:

    M(λ) s = A x(λ) − b,   M(λ) = A_F P_F⁻¹ A_Fᵀ  (F = coordinates with lb < u_i < ub),   (D2)

followed by an *exact* line search along s (g restricted to the ray is piecewise quadratic;
its derivative is piecewise linear and decreasing, with breakpoints where some u_i crosses a
bound, so the maximiser is found by walking the sorted breakpoints). Once the active set of
the solution is identified a full Newton step lands on the solution, so the method terminates
after a few iterations, and warm-started from the previous control step's λ it usually needs
one. At termination x = x(λ) satisfies stationarity, the box and complementarity *by
construction*, with

    y = λ,    z_box = P (u(λ) − x(λ))     (P x + q + Aᵀ y + z_box = 0, base.py convention),

so the only KKT condition left to check is ‖A x − b‖∞ — the stopping test.

When the equality misses the box (the dual is unbounded above: a ray along which the
derivative never drops to 0) or Newton does not converge, the backend computes the
lexicographic least-squares compromise of :func:`least_squares_in_box`:

    stage 1:  x₁ ∈ argmin_{lb≤x≤ub} ‖A x − b‖²              (bounded-variable least squares)
    stage 2:  min ½xᵀPx + qᵀx  s.t.  A x = A x₁, lb ≤ x ≤ ub   (the QP above, feasible)

All minimisers of stage 1 share A x₁ (the projection of b onto the polytope A·box is unique),
so stage 2 picks the QP-optimal one among them. The step is reported ``infeasible`` when the
stage-1 residual exceeds ``feas_tol``; the status is ``optimal`` only when the KKT
certificate of :func:`kkt_certificate` of the *original* problem holds to ``cert_tol``.

The numerical cores are compiled with numba (``cache=True``); the first call compiles them.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numba
import numpy as np
import qpsolvers

from .base import Backend, StepSolution, Status

# Core return codes.
_OK = 0            # converged: ‖A x − b‖∞ ≤ tol
_UNBOUNDED = 1     # dual ray found: equality misses the box (infeasible, to be confirmed)
_MAXITER = 2       # no convergence within the iteration limit


# ---------------------------------------------------------------------------------------
# numba kernels
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _clip(v: float, lo: float, hi: float) -> float:
    if v <= lo:
        return lo
    if v >= hi:
        return hi
    return v


@numba.njit(cache=True)
def _primal(d, q, A, lb, ub, lam, x, u):
    """(D1): u = −P⁻¹(q + Aᵀλ), x = clip(u, lb, ub)."""
    m, n = A.shape
    for i in range(n):
        acc = q[i]
        for k in range(m):
            acc += A[k, i] * lam[k]
        u[i] = -acc / d[i]
        x[i] = _clip(u[i], lb[i], ub[i])


@numba.njit(cache=True)
def _dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lamc, sinv):
    """Semismooth Newton (D2) with exact line search on A x(λ) = b; λ updated in place.

    With ``sinv`` = 1/σ > 0 it maximises the proximal dual g(λ) − ‖λ − λc‖²/(2σ) instead,
    i.e. solves A x(λ) − b − (λ − λc)/σ = 0 (one step of the proximal-point method, the
    augmented-Lagrangian step on the primal; its Newton matrix M + I/σ is never singular).
    On return x = x(λ), u = u(λ). Returns (code, iterations).
    """
    m, n = A.shape
    F = np.empty(m)
    s = np.empty(m)
    r2 = np.empty(m)
    M = np.empty((m, m))
    L = np.empty((m, m))
    w = np.empty(n)
    v = np.empty(n)
    bp = np.empty(2 * n)
    lbest = lam.copy()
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
        # (D1): u = −P⁻¹(q + Aᵀλ), x = clip(u); ux = the rounding scale of u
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
            x[i] = _clip(ui, lb[i], ub[i])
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
            return _OK, it
        # at the rounding floor of x(λ) (large |λ|): stop once the residual stalls, at the best λ
        if res <= 8.0 * 2.2e-16 * rowabs * ux:
            if res < best:
                best = res
                for k in range(m):
                    lbest[k] = lam[k]
                stall = 0
            else:
                stall += 1
            if stall >= 2 or it >= maxit:
                for k in range(m):
                    lam[k] = lbest[k]
                _primal(d, q, A, lb, ub, lam, x, u)
                return _OK, it
        if it >= maxit:
            return _MAXITER, it
        it += 1
        # M = A_F P_F⁻¹ A_Fᵀ + I/σ (lower triangle)
        for k in range(m):
            for l in range(m):
                M[k, l] = 0.0
            M[k, k] = sinv
        for i in range(n):
            if lb[i] < u[i] < ub[i]:
                di = 1.0 / d[i]
                for k in range(m):
                    aki = A[k, i] * di
                    if aki != 0.0:
                        for l in range(k + 1):
                            M[k, l] += aki * A[l, i]
        maxdiag = 0.0
        for k in range(m):
            if M[k, k] > maxdiag:
                maxdiag = M[k, k]
        mu = 1e-13 * maxdiag if maxdiag > 0.0 else 1.0
        # Cholesky of M + μI
        for k in range(m):
            for l in range(k + 1):
                acc = M[k, l] + (mu if k == l else 0.0)
                for j in range(l):
                    acc -= L[k, j] * L[l, j]
                if k == l:
                    if acc <= mu * 1e-3:
                        acc = mu
                    L[k, k] = math.sqrt(acc)
                else:
                    L[k, l] = acc / L[l, l]
        # s = (M + μI)⁻¹ F, plus one refinement step towards M⁻¹F
        for k in range(m):
            r2[k] = F[k]
            s[k] = 0.0
        for rep in range(2):
            for k in range(m):
                acc = r2[k]
                for j in range(k):
                    acc -= L[k, j] * r2[j]
                r2[k] = acc / L[k, k]
            for k in range(m - 1, -1, -1):
                acc = r2[k]
                for j in range(k + 1, m):
                    acc -= L[j, k] * r2[j]
                r2[k] = acc / L[k, k]
            for k in range(m):
                s[k] += r2[k]
            if rep == 0:
                # residual F − M s with the unregularised M (symmetric, lower stored)
                for k in range(m):
                    acc = F[k]
                    for l in range(m):
                        mkl = M[k, l] if l <= k else M[l, k]
                        acc -= mkl * s[l]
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
            return _MAXITER, it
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
                    bp[nb] = t1
                    nb += 1
                t2 = (u[i] - ub[i]) / vi
                if t2 > 0.0 and t2 < np.inf:
                    bp[nb] = t2
                    nb += 1
        for j in range(1, nb):  # insertion sort
            key = bp[j]
            h = j - 1
            while h >= 0 and bp[h] > key:
                bp[h + 1] = bp[h]
                h -= 1
            bp[h + 1] = key
        tprev = 0.0
        dpprev = dp0
        tstar = -1.0
        for j in range(nb):
            t = bp[j]
            if t <= tprev:
                continue
            dp = -sb - t * ss
            for i in range(n):
                dp += w[i] * _clip(u[i] - t * v[i], lb[i], ub[i])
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
                return _UNBOUNDED, it
            tstar = tprev + dpprev / slope
        for k in range(m):
            lam[k] += tstar * s[k]


@numba.njit(cache=True)
def _prox_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, sinv_rel, maxouter):
    """Proximal-point method on the dual (augmented Lagrangian), each step by :func:`_dual_newton`.

    For degenerate feasible problems (b on the boundary of A·box, as in stage 2 of the
    compromise), where the plain Newton matrix is singular at the solution. σ is set to
    1 / (sinv_rel · max diag(A P⁻¹ Aᵀ)). Returns (code, iterations).
    """
    m, n = A.shape
    maxdiag = 0.0
    for k in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[k, i] * A[k, i] / d[i]
        maxdiag = max(maxdiag, acc)
    sinv = sinv_rel * maxdiag if maxdiag > 0.0 else sinv_rel
    lamc = lam.copy()
    total = 0
    for outer in range(maxouter):
        code, it = _dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, 0.1 * tol, lamc, sinv)
        total += it
        if _eq_res(A, b, x) <= tol:
            return _OK, total
        for k in range(m):
            lamc[k] = lam[k]
    return _MAXITER, total


@numba.njit(cache=True)
def _bvls(A, b, lb, ub, x, maxit):
    """Stage 1: x ∈ argmin_{lb≤x≤ub} ‖A x − b‖² by a primal active-set method (in place).

    Working set W = coordinates held at a bound; on the free set F the step is the
    minimum-norm least-squares correction p_F = A_F⁺ (b − A x) (robust to rank-deficient
    A_F), shortened to stay in the box (the first blocking coordinate joins W). At a
    subproblem optimum the gradient g = Aᵀ(A x − b) is checked on W (g_i ≥ 0 at a lower
    bound, ≤ 0 at an upper one) and the most violating coordinate leaves W; its step then
    moves it strictly inwards. Returns the number of iterations (−1: limit reached).
    """
    m, n = A.shape
    free = np.zeros(n, dtype=np.bool_)
    r = np.empty(m)
    idx = np.empty(n, dtype=np.int64)
    anorm = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += A[k, i] * A[k, i]
        anorm[i] = math.sqrt(acc)
        xi = _clip(0.0, lb[i], ub[i])
        x[i] = xi
        free[i] = lb[i] < xi < ub[i]
        if anorm[i] == 0.0:
            free[i] = False  # a zero column never changes the residual
    it = 0
    while it < maxit:
        it += 1
        for k in range(m):
            acc = b[k]
            for i in range(n):
                acc -= A[k, i] * x[i]
            r[k] = acc
        nf = 0
        for i in range(n):
            if free[i]:
                idx[nf] = i
                nf += 1
        if nf > 0:
            AF = np.empty((m, nf))
            for j in range(nf):
                for k in range(m):
                    AF[k, j] = A[k, idx[j]]
            p = np.linalg.lstsq(AF, r, 1e-12)[0]
            alpha = 1.0
            jblock = -1
            for j in range(nf):
                i = idx[j]
                pj = p[j]
                if pj > 0.0 and ub[i] < np.inf:
                    a = (ub[i] - x[i]) / pj
                    if a < alpha:
                        alpha = a
                        jblock = j
                elif pj < 0.0 and lb[i] > -np.inf:
                    a = (lb[i] - x[i]) / pj
                    if a < alpha:
                        alpha = a
                        jblock = j
            if alpha < 0.0:
                alpha = 0.0
            for j in range(nf):
                i = idx[j]
                x[i] = _clip(x[i] + alpha * p[j], lb[i], ub[i])
            if jblock >= 0:
                i = idx[jblock]
                x[i] = ub[i] if p[jblock] > 0.0 else lb[i]
                free[i] = False
                continue
            for k in range(m):
                acc = b[k]
                for i in range(n):
                    acc -= A[k, i] * x[i]
                r[k] = acc
        rn = 0.0
        for k in range(m):
            rn += r[k] * r[k]
        rn = math.sqrt(rn)
        best = 0.0
        jbest = -1
        for i in range(n):
            if free[i] or not lb[i] < ub[i] or anorm[i] == 0.0:
                continue
            g = 0.0
            for k in range(m):
                g -= A[k, i] * r[k]
            thr = 1e-11 * anorm[i] * rn + 1e-300
            if x[i] <= lb[i] and g < -thr:
                viol = -g / anorm[i]
            elif x[i] >= ub[i] and g > thr:
                viol = g / anorm[i]
            else:
                viol = 0.0
            if viol > best:
                best = viol
                jbest = i
        if jbest < 0:
            return it
        free[jbest] = True
    return -1


@numba.njit(cache=True)
def _check(P, q, A, b, lb, ub):
    """0 when the data fit the backend; else an error code (see ``_CHECK_MESSAGES``)."""
    m, n = A.shape
    if P.shape[0] != n or P.shape[1] != n or q.shape[0] != n or b.shape[0] != m \
            or lb.shape[0] != n or ub.shape[0] != n:
        return 1
    for i in range(n):
        for j in range(n):
            if i == j:
                if not (P[i, i] > 0.0 and P[i, i] < np.inf):
                    return 2
            elif P[i, j] != 0.0:
                return 3
        if not (abs(q[i]) < np.inf):
            return 4
        if not lb[i] <= ub[i]:
            return 5
        for k in range(m):
            if not abs(A[k, i]) < np.inf:
                return 4
    for k in range(m):
        if not abs(b[k]) < np.inf:
            return 4
    return 0


_CHECK_MESSAGES = {
    1: "inconsistent problem dimensions",
    2: "P must have a positive finite diagonal",
    3: "the reference backend needs a diagonal P",
    4: "q, A, b must be finite",
    5: "empty or invalid box (lb > ub or NaN)",
}


@numba.njit(cache=True)
def _diag(P, d):
    n = P.shape[0]
    for i in range(n):
        d[i] = P[i, i]


@numba.njit(cache=True)
def _eq_res(A, b, x):
    m, n = A.shape
    res = 0.0
    for k in range(m):
        acc = -b[k]
        for i in range(n):
            acc += A[k, i] * x[i]
        if abs(acc) > res:
            res = abs(acc)
    return res


@numba.njit(cache=True)
def _stage2(d, q, A, lb, ub, x1, lam, x, u, maxit):
    """Stage 2 of the compromise: the QP with b replaced by A x₁ (feasible by construction).

    Plain Newton from λ = 0, then (b₂ = A x₁ lies on the boundary of A·box, where the plain
    Newton matrix is singular at the solution) the proximal-point variant. λ, x, u out.
    Returns (code, iterations); on failure x = x₁.
    """
    m, n = A.shape
    b2 = np.empty(m)
    bn = 0.0
    for k in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[k, i] * x1[i]
        b2[k] = acc
        bn = max(bn, abs(acc))
    tol2 = 1e-13 * (1.0 + bn)
    for k in range(m):
        lam[k] = 0.0
    code, it = _dual_newton(d, q, A, b2, lb, ub, lam, x, u, maxit, tol2, lam, 0.0)
    if code != _OK:
        for k in range(m):
            lam[k] = 0.0
        code, it3 = _prox_newton(d, q, A, b2, lb, ub, lam, x, u, maxit, tol2, 1e-10, 20)
        it += it3
    if code != _OK:
        for i in range(n):
            x[i] = x1[i]
    return code, it


@numba.njit(cache=True)
def _lexls(d, q, A, b, lb, ub, lam, x, u, maxit):
    """Least-squares compromise: stage 1 (:func:`_bvls`), then :func:`_stage2`.

    λ (in/out) is the stage-2 multiplier. Returns (code of stage 2, iterations, stage-1
    residual ‖A x₁ − b‖∞, stage-1 success flag).
    """
    m, n = A.shape
    x1 = np.empty(n)
    it1 = _bvls(A, b, lb, ub, x1, 20 * n + 50)
    r1 = _eq_res(A, b, x1)
    code, it2 = _stage2(d, q, A, lb, ub, x1, lam, x, u, maxit)
    # BVLS may stop on its iteration cap while cycling at a degenerate vertex; a zero
    # residual is the global minimum of stage 1 all the same.
    bmax = 0.0
    for k in range(m):
        bmax = max(bmax, abs(b[k]))
    ok1 = it1 >= 0 or r1 <= 1e-13 * (1.0 + bmax)
    return code, max(it1, 0) + it2, r1, ok1


@numba.njit(cache=True)
def _cert_d(d, q, A, b, lb, ub, x, y, z):
    """max of the :func:`kkt_certificate` entries for P = diag(d) (compiled)."""
    m, n = A.shape
    worst = 0.0
    for i in range(n):
        acc = d[i] * x[i] + q[i] + z[i]
        for k in range(m):
            acc += A[k, i] * y[k]
        worst = max(worst, abs(acc))
        worst = max(worst, lb[i] - x[i], x[i] - ub[i])
        zi = z[i]
        if zi > 0.0:
            if ub[i] == np.inf:
                worst = max(worst, zi)
            else:
                worst = max(worst, zi * min(1.0, abs(ub[i] - x[i])))
        elif zi < 0.0:
            if lb[i] == -np.inf:
                worst = max(worst, -zi)
            else:
                worst = max(worst, -zi * min(1.0, abs(x[i] - lb[i])))
    return max(worst, _eq_res(A, b, x))


@numba.njit(cache=True)
def _floor(d, q, A, x, y):
    """Rounding floor of the stationarity residual: 64 ε · maxᵢ(|d_i x_i| + |q_i| + Σ_k |A_ki y_k|)."""
    m, n = A.shape
    sc = 0.0
    for i in range(n):
        acc = abs(d[i] * x[i]) + abs(q[i])
        for k in range(m):
            acc += abs(A[k, i] * y[k])
        sc = max(sc, acc)
    return 64.0 * 2.220446049250313e-16 * sc


# status codes of _solve
_ST_OPTIMAL = 0
_ST_INFEASIBLE = 1
_ST_INACCURATE = 2


@numba.njit(cache=True)
def _solve(P, q, A, b, lb, ub, lam, out, maxit, tol_rel, warm, cert_tol, feas_tol):
    """One backend step. Writes [x, y, z_box] into ``out`` (length 2n + m); λ in/out.

    1. Newton from the previous λ (``warm``) or 0; done when the certificate holds.
    2. Otherwise stage 1 of the compromise decides: ‖A x₁ − b‖∞ > feas_tol → infeasible,
       return the compromise (stage 2 from x₁).
    3. Feasible: Newton from λ = 0 (if 1. was warm), then the proximal variant from 0;
       last resort stage 2 on A x₁ (status optimal only if the certificate holds).

    Returns (status, iterations, r1, cert, fallback): status 0 optimal, 1 infeasible,
    2 inaccurate, < 0 bad input (−code of :func:`_check`).
    """
    m, n = A.shape
    bad = _check(P, q, A, b, lb, ub)
    if bad != 0:
        for i in range(out.shape[0]):
            out[i] = 0.0
        return -bad, 0, 0.0, 0.0, False
    x = out[:n]
    y = out[n:n + m]
    z = out[n + m:]
    d = np.empty(n)
    u = np.empty(n)
    _diag(P, d)
    bn = 0.0
    for k in range(m):
        bn = max(bn, abs(b[k]))
    tol = tol_rel * (1.0 + bn)
    if not warm:
        for k in range(m):
            lam[k] = 0.0
    code, it = _dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lam, 0.0)
    status = _ST_INACCURATE
    r1 = 0.0
    fallback = False
    if code == _OK:
        for k in range(m):
            y[k] = lam[k]
        for i in range(n):
            z[i] = d[i] * (u[i] - x[i])
        cert = _cert_d(d, q, A, b, lb, ub, x, y, z)
        if cert <= cert_tol + _floor(d, q, A, x, y):
            return _ST_OPTIMAL, it, r1, cert, fallback
    fallback = True
    x1 = np.empty(n)
    it1 = _bvls(A, b, lb, ub, x1, 20 * n + 50)
    it += max(it1, 0)
    r1 = _eq_res(A, b, x1)
    if r1 <= feas_tol or it1 < 0:
        # feasible (or undecided): retry cold, then the proximal variant
        for attempt in range(2):
            if attempt == 0 and not warm:
                continue
            for k in range(m):
                lam[k] = 0.0
            if attempt == 0:
                code, it2 = _dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lam, 0.0)
            else:
                code, it2 = _prox_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, 1e-10, 20)
            it += it2
            if code == _OK:
                for k in range(m):
                    y[k] = lam[k]
                for i in range(n):
                    z[i] = d[i] * (u[i] - x[i])
                cert = _cert_d(d, q, A, b, lb, ub, x, y, z)
                if cert <= cert_tol + _floor(d, q, A, x, y):
                    return _ST_OPTIMAL, it, r1, cert, fallback
    code, it2 = _stage2(d, q, A, lb, ub, x1, lam, x, u, maxit)
    it += it2
    for k in range(m):
        y[k] = lam[k]
    for i in range(n):
        z[i] = d[i] * (u[i] - x[i])
    cert = _cert_d(d, q, A, b, lb, ub, x, y, z)
    if r1 > feas_tol and it1 >= 0:
        status = _ST_INFEASIBLE
    elif cert <= cert_tol + _floor(d, q, A, x, y):
        status = _ST_OPTIMAL
    return status, it, r1, cert, fallback


# ---------------------------------------------------------------------------------------
# certificate
# ---------------------------------------------------------------------------------------


def kkt_certificate(problem: qpsolvers.Problem, x: np.ndarray, y: np.ndarray | None,
                    z_box: np.ndarray | None) -> dict[str, float]:
    """KKT residuals of (3.10) at (x, y, z_box), in the convention P x + q + Aᵀy + z_box = 0.

    Entries (all ∞-norms, floats):

    - ``stationarity``: ‖P x + q + Aᵀ y + z_box‖;
    - ``primal_eq``: ‖A x − b‖;
    - ``primal_box``: max(0, lb − x, x − ub);
    - ``complementarity``: max_i |z_i| · min(1, δ_i), δ_i the distance of x_i to the bound
      that the sign of z_i declares active (ub_i for z_i > 0, lb_i for z_i < 0; +∞ when that
      bound is infinite), i.e. |z_i| where x_i is well inside the box and |z_i|·δ_i near it;
    - ``dual_sign``: max_i of |z_i| where the sign of z_i names an infinite bound (z_i > 0 with
      ub_i = +∞ or z_i < 0 with lb_i = −∞);
    - ``max``: the largest of the above.

    Missing y (no equality rows) or z_box count as zeros.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    P = problem.P
    Px = P @ x
    g = np.asarray(Px, dtype=float).ravel() + (problem.q if problem.q is not None else 0.0)
    z = np.zeros(n) if z_box is None else np.asarray(z_box, dtype=float)
    lb = np.full(n, -np.inf) if problem.lb is None else np.asarray(problem.lb, dtype=float)
    ub = np.full(n, np.inf) if problem.ub is None else np.asarray(problem.ub, dtype=float)
    peq = 0.0
    if problem.A is not None and problem.A.shape[0] > 0:
        A = problem.A
        yy = np.zeros(A.shape[0]) if y is None else np.asarray(y, dtype=float)
        g = g + A.T @ yy
        peq = float(np.max(np.abs(A @ x - problem.b)))
    stat = float(np.max(np.abs(g + z))) if n else 0.0
    pbox = float(max(0.0, np.max(lb - x, initial=0.0), np.max(x - ub, initial=0.0)))
    with np.errstate(invalid="ignore"):
        dist = np.where(z > 0, ub - x, np.where(z < 0, x - lb, 0.0))
    dist = np.where(np.isnan(dist), np.inf, np.abs(dist))
    comp = float(np.max(np.abs(z) * np.minimum(1.0, dist), initial=0.0))
    sign = np.where((z > 0) & np.isposinf(ub), z, 0.0) - np.where((z < 0) & np.isneginf(lb), z, 0.0)
    dsign = float(np.max(sign, initial=0.0))
    out = {"stationarity": stat, "primal_eq": peq, "primal_box": pbox,
           "complementarity": comp, "dual_sign": dsign}
    out["max"] = max(out.values())
    return out


# ---------------------------------------------------------------------------------------
# Python entry points
# ---------------------------------------------------------------------------------------


def _arrays(problem: qpsolvers.Problem):
    """The problem's data as float64 C-contiguous arrays (P dense), lb/ub filled with ±inf."""
    P = problem.P
    if hasattr(P, "toarray"):
        P = P.toarray()
    P = np.ascontiguousarray(P, dtype=float)
    n = P.shape[0]
    q = np.zeros(n) if problem.q is None else np.ascontiguousarray(problem.q, dtype=float).ravel()
    if problem.A is None:
        A = np.zeros((0, n))
        b = np.zeros(0)
    else:
        A = problem.A.toarray() if hasattr(problem.A, "toarray") else problem.A
        A = np.ascontiguousarray(A, dtype=float).reshape(-1, n)
        b = np.ascontiguousarray(problem.b, dtype=float).ravel()
    lb = np.full(n, -np.inf) if problem.lb is None else np.ascontiguousarray(problem.lb, dtype=float).ravel()
    ub = np.full(n, np.inf) if problem.ub is None else np.ascontiguousarray(problem.ub, dtype=float).ravel()
    return P, q, A, b, lb, ub


def _validate(P, q, A, b, lb, ub) -> str | None:
    if P.ndim != 2 or P.shape[0] != P.shape[1]:
        return "P must be square"
    if q.ndim != 1 or A.ndim != 2 or b.ndim != 1 or lb.ndim != 1 or ub.ndim != 1:
        return "inconsistent problem dimensions"
    code = _check(P, q, A, b, lb, ub)
    return _CHECK_MESSAGES[code] if code else None


def _error(n: int, m: int, msg: str, t0: int) -> StepSolution:
    return StepSolution(x=np.zeros(n), status=Status.ERROR, solve_ns=time.perf_counter_ns() - t0,
                        info={"error": msg})


def least_squares_in_box(problem: qpsolvers.Problem) -> StepSolution:
    """The lexicographic least-squares compromise of (3.10), the loop's fallback step.

        stage 1:  r* = min_{lb≤x≤ub} ‖A x − b‖²
        stage 2:  min ½ xᵀPx + qᵀx  s.t.  A x = A x₁,  lb ≤ x ≤ ub

    (every stage-1 minimiser x₁ has the same A x₁, so stage 2 is feasible; for P = 2I,
    q = 0 it is the minimum-norm ω among the best-effort ones). Stage 1 is a bounded-variable
    least-squares active-set method (minimum-norm steps, robust to rank-deficient A), stage 2
    the dual Newton method of this module. Status ``optimal`` means stage 2 was solved to its
    KKT certificate; y and z_box are the stage-2 multipliers. ``info`` holds
    ``stage1_residual`` (‖A x₁ − b‖∞) and ``residual`` (‖A x − b‖∞).
    """
    t0 = time.perf_counter_ns()
    try:
        P, q, A, b, lb, ub = _arrays(problem)
    except Exception as exc:  # malformed input
        return _error(0 if problem.P is None else np.shape(problem.P)[0], 0, str(exc), t0)
    n, m = P.shape[0], A.shape[0]
    msg = _validate(P, q, A, b, lb, ub)
    if msg is not None:
        return _error(n, m, msg, t0)
    d = np.ascontiguousarray(np.diag(P))
    lam = np.zeros(m)
    x = np.empty(n)
    u = np.empty(n)
    try:
        code, it, r1, ok1 = _lexls(d, q, A, b, lb, ub, lam, x, u, 100)
    except Exception as exc:  # pragma: no cover - LAPACK failure inside the core
        return _error(n, m, f"least-squares core failed: {exc}", t0)
    z = d * (u - x)
    status = Status.OPTIMAL if (code == _OK and ok1) else Status.INACCURATE
    ns = time.perf_counter_ns() - t0
    res = float(np.max(np.abs(A @ x - b))) if m else 0.0
    # stationarity, sign and complementarity of stage 2 hold by construction up to the
    # rounding of u(λ), i.e. ≈ ε·‖Aᵀy‖: report the certificate and that scale
    kkt = float(_cert_d(d, q, A, A @ x, lb, ub, x, lam, z))
    scale = float(1.0 + np.max(np.abs(A.T @ lam), initial=0.0))
    return StepSolution(x=x, status=status, iterations=int(it), y=lam, z_box=z, solve_ns=ns,
                        info={"stage1_residual": float(r1), "residual": res, "kkt": kkt,
                              "dual_scale": scale})


class ReferenceBackend(Backend):
    """Exact solver of (3.10): dual semismooth Newton with exact line search, warm-started.

    See the module docstring for the method. Per step: ``optimal`` when the KKT certificate
    (:func:`kkt_certificate`) holds to ``cert_tol`` (the Newton stop is ‖A x − b‖∞ ≤
    ``tol``·(1 + ‖b‖∞), all other conditions hold by construction); otherwise the
    least-squares compromise (:func:`least_squares_in_box`) is returned, with status
    ``infeasible`` when its stage-1 residual exceeds ``feas_tol``.

    Settings:
        tol: relative stopping tolerance of the Newton iteration on ‖A x − b‖∞.
        cert_tol: absolute KKT tolerance under which a solution is called optimal.
        feas_tol: stage-1 residual ‖A x₁ − b‖∞ above which the step is infeasible.
        max_iter: Newton iteration limit (per stage).
        warm_start: start from the previous step's λ.

    ``info`` carries ``fallback`` (True when the compromise was computed) and, then,
    ``stage1_residual``; y and z_box are always filled so that a caller can evaluate
    :func:`kkt_certificate`.
    """

    name = "reference"
    is_qp_solver = True
    SETTINGS = {"tol": 1e-13, "cert_tol": 1e-10, "feas_tol": 1e-9, "max_iter": 50, "warm_start": True}

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        self._lam: np.ndarray | None = None
        self._tol = float(self.settings["tol"])
        self._cert_tol = float(self.settings["cert_tol"])
        self._feas_tol = float(self.settings["feas_tol"])
        self._maxit = int(self.settings["max_iter"])
        self._warm = bool(self.settings["warm_start"])
        self._key: tuple | None = None
        self._core = None

    def reset(self) -> None:
        """Forget the warm-start multiplier."""
        self._lam = None

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """Solve (3.10) exactly, or return the least-squares compromise (see class doc)."""
        t0 = time.perf_counter_ns()
        P, q, A, b, lb, ub = problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub
        key = (id(P), id(q), id(A), id(b), id(lb), id(ub))
        setup = 0
        if key != self._key:
            try:
                P, q, A, b, lb, ub = _arrays(problem)
            except Exception as exc:
                self._key = None
                n = np.shape(problem.P)[0] if problem.P is not None else 0
                return _error(n, 0, f"malformed problem: {exc}", t0)
            msg = _validate(P, q, A, b, lb, ub)
            if msg is not None:
                self._key = None
                return _error(P.shape[0], A.shape[0], msg, t0)
            # later steps skip this when the problem's own arrays can go to the core as they are
            self._key = key if _fast_ok(problem.P, problem.q, problem.A, problem.b,
                                        problem.lb, problem.ub) else None
            if self._lam is None or self._lam.shape[0] != A.shape[0]:
                self._lam = np.zeros(A.shape[0])
            self._core = None  # set after this step's (dispatched) call
            setup_pending = True
            setup = time.perf_counter_ns() - t0
        else:
            setup_pending = False
            if self._lam is None:
                self._lam = np.zeros(A.shape[0])
        m, n = A.shape[0], A.shape[1]
        out = np.empty(2 * n + m)
        args = (P, q, A, b, lb, ub, self._lam, out, self._maxit, self._tol, self._warm,
                self._cert_tol, self._feas_tol)
        core = self._core if self._key is not None else None
        t1 = time.perf_counter_ns()
        try:
            if core is not None:
                st, it, r1, cert, fb = core(*args)
            else:
                st, it, r1, cert, fb = _solve(*args)
        except Exception as exc:  # pragma: no cover - numba errors on unexpected input
            self._lam = None
            self._key = None
            return _error(n, m, f"reference core failed: {exc}", t0)
        ns = time.perf_counter_ns() - t1
        if setup_pending and self._key is not None:
            self._core = _entry_point(args)
        if st < 0:
            self._key = None
            return _error(n, m, _CHECK_MESSAGES[-st], t0)
        if fb and not np.all(np.isfinite(self._lam)):
            self._lam[:] = 0.0
        info = {"fallback": fb, "kkt": cert}
        if fb:
            info["stage1_residual"] = r1
        # positional: (x, status, iterations, y, z_box, solve_ns, setup_ns, info) — cheaper
        return StepSolution(out[:n], _STATUS[st], it, out[n:n + m], out[n + m:], ns, setup, info)


def _entry_point(args: tuple):
    """The compiled entry of :func:`_solve` for these argument types (skips numba's dispatch
    on later steps with the same arrays); None when not found."""
    try:
        sig = tuple(numba.typeof(a) for a in args)
        cres = _solve.overloads.get(sig)
        return None if cres is None else cres.entry_point
    except Exception:  # pragma: no cover - numba internals changed
        return None


_STATUS = {_ST_OPTIMAL: Status.OPTIMAL, _ST_INFEASIBLE: Status.INFEASIBLE,
           _ST_INACCURATE: Status.INACCURATE}


def _fast_ok(P, q, A, b, lb, ub) -> bool:
    """True when the arrays can go to the numba core as they are (dense float64, contiguous)."""
    for a in (P, q, A, b, lb, ub):
        if type(a) is not np.ndarray or a.dtype != np.float64 or not a.flags.c_contiguous:
            return False
    n = P.shape[0]
    return (P.ndim == 2 and A.ndim == 2 and q.ndim == 1 and b.ndim == 1 and A.shape[1] == n
            and lb.shape == (n,) and ub.shape == (n,) and q.shape == (n,) and b.shape == (A.shape[0],))
