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
so stage 2 picks the QP-optimal one among them. Stage 1 is an active-set bounded least-
squares method whose free-set solves are a pivoted Householder QR over a workspace kept by
the backend (no allocation); within a run of infeasible control steps it starts from the
previous step's working set and skips the Newton attempt. Stage 2 is tried in closed form
first (the bound set of x₁ kept, an equality-constrained QP on the inside coordinates plus
the dual ray −t r, r = b − A x₁), then with the stage-1-determined bounds pinned, each
accepted only with its KKT certificate and moderate multipliers; degenerate compromises
(stage 2 ill-conditioned in A x₁) take the legacy path (cold LAPACK-based stage 1, general
stage 2). The step is reported ``infeasible`` when the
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


@numba.njit(cache=True, error_model="numpy")
def _clip(v: float, lo: float, hi: float) -> float:
    if v <= lo:
        return lo
    if v >= hi:
        return hi
    return v


@numba.njit(cache=True, error_model="numpy")
def _primal(d, q, A, lb, ub, lam, x, u):
    """(D1): u = −P⁻¹(q + Aᵀλ), x = clip(u, lb, ub)."""
    m, n = A.shape
    for i in range(n):
        acc = q[i]
        for k in range(m):
            acc += A[k, i] * lam[k]
        u[i] = -acc / d[i]
        x[i] = _clip(u[i], lb[i], ub[i])


@numba.njit(cache=True, error_model="numpy")
def _dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lamc, sinv, wk, o0):
    """Semismooth Newton (D2) with exact line search on A x(λ) = b; λ updated in place.

    With ``sinv`` = 1/σ > 0 it maximises the proximal dual g(λ) − ‖λ − λc‖²/(2σ) instead,
    i.e. solves A x(λ) − b − (λ − λc)/σ = 0 (one step of the proximal-point method, the
    augmented-Lagrangian step on the primal; its Newton matrix M + I/σ is never singular).
    ``wk[o0:]``: float workspace of at least :func:`_nw_size` (m, n) entries (nothing is
    allocated here). On return x = x(λ), u = u(λ). Returns (code, iterations).
    """
    m, n = A.shape
    # workspace layout (indexed directly: a view costs a reference count per call)
    oF = o0         # F (residual)
    oS = o0 + m     # s (Newton step)
    oR = o0 + 2 * m  # r2 (solve / refinement vector)
    oB = o0 + 3 * m  # λ best (rounding-floor stop)
    oM = o0 + 4 * m  # M (m×m, row-major, lower triangle used)
    oL = oM + m * m  # L (Cholesky factor)
    oW = oL + m * m  # w = Aᵀs
    oV = oW + n      # v = P⁻¹w
    oP = oV + n      # breakpoints (2n)
    for k in range(m):
        wk[oB + k] = lam[k]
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
            wk[oF + k] = acc
            if abs(acc) > res:
                res = abs(acc)
        if res <= tol:
            return _OK, it
        # at the rounding floor of x(λ) (large |λ|): stop once the residual stalls, at the best λ
        if res <= 8.0 * 2.2e-16 * rowabs * ux:
            if res < best:
                best = res
                for k in range(m):
                    wk[oB + k] = lam[k]
                stall = 0
            else:
                stall += 1
            if stall >= 2 or it >= maxit:
                for k in range(m):
                    lam[k] = wk[oB + k]
                _primal(d, q, A, lb, ub, lam, x, u)
                return _OK, it
        if it >= maxit:
            return _MAXITER, it
        it += 1
        # M = A_F P_F⁻¹ A_Fᵀ + I/σ (lower triangle)
        for k in range(m):
            for l in range(m):
                wk[oM + k * m + l] = 0.0
            wk[oM + k * m + k] = sinv
        for i in range(n):
            if lb[i] < u[i] < ub[i]:
                di = 1.0 / d[i]
                for k in range(m):
                    aki = A[k, i] * di
                    if aki != 0.0:
                        for l in range(k + 1):
                            wk[oM + k * m + l] += aki * A[l, i]
        maxdiag = 0.0
        for k in range(m):
            if wk[oM + k * m + k] > maxdiag:
                maxdiag = wk[oM + k * m + k]
        mu = 1e-13 * maxdiag if maxdiag > 0.0 else 1.0
        # Cholesky of M + μI
        for k in range(m):
            for l in range(k + 1):
                acc = wk[oM + k * m + l] + (mu if k == l else 0.0)
                for j in range(l):
                    acc -= wk[oL + k * m + j] * wk[oL + l * m + j]
                if k == l:
                    if acc <= mu * 1e-3:
                        acc = mu
                    wk[oL + k * m + k] = math.sqrt(acc)
                else:
                    wk[oL + k * m + l] = acc / wk[oL + l * m + l]
        # s = (M + μI)⁻¹ F, plus one refinement step towards M⁻¹F
        for k in range(m):
            wk[oR + k] = wk[oF + k]
            wk[oS + k] = 0.0
        for rep in range(2):
            for k in range(m):
                acc = wk[oR + k]
                for j in range(k):
                    acc -= wk[oL + k * m + j] * wk[oR + j]
                wk[oR + k] = acc / wk[oL + k * m + k]
            for k in range(m - 1, -1, -1):
                acc = wk[oR + k]
                for j in range(k + 1, m):
                    acc -= wk[oL + j * m + k] * wk[oR + j]
                wk[oR + k] = acc / wk[oL + k * m + k]
            for k in range(m):
                wk[oS + k] += wk[oR + k]
            if rep == 0:
                # residual F − M s with the unregularised M (symmetric, lower stored)
                for k in range(m):
                    acc = wk[oF + k]
                    for l in range(m):
                        mkl = wk[oM + k * m + l] if l <= k else wk[oM + l * m + k]
                        acc -= mkl * wk[oS + l]
                    wk[oR + k] = acc
        # exact line search on φ(t) = g(λ + t s) [− ‖λ + t s − λc‖²/(2σ)]:
        # φ'(t) = wᵀx(t) − sᵀb [− (sᵀ(λ − λc) + t‖s‖²)/σ],  u(t) = u − t v
        sb = 0.0
        dp0 = 0.0
        ss = 0.0
        for k in range(m):
            sb += wk[oS + k] * b[k]
            dp0 += wk[oS + k] * wk[oF + k]
            ss += wk[oS + k] * wk[oS + k]
            if sinv > 0.0:
                sb += sinv * wk[oS + k] * (lam[k] - lamc[k])
        ss *= sinv
        if not dp0 > 0.0:
            return _MAXITER, it
        nb = 0
        for i in range(n):
            acc = 0.0
            for k in range(m):
                acc += A[k, i] * wk[oS + k]
            wk[oW + i] = acc
            vi = acc / d[i]
            wk[oV + i] = vi
            if vi != 0.0:
                t1 = (u[i] - lb[i]) / vi
                if t1 > 0.0 and t1 < np.inf:
                    wk[oP + nb] = t1
                    nb += 1
                t2 = (u[i] - ub[i]) / vi
                if t2 > 0.0 and t2 < np.inf:
                    wk[oP + nb] = t2
                    nb += 1
        for j in range(1, nb):  # insertion sort
            key = wk[oP + j]
            h = j - 1
            while h >= 0 and wk[oP + h] > key:
                wk[oP + h + 1] = wk[oP + h]
                h -= 1
            wk[oP + h + 1] = key
        tprev = 0.0
        dpprev = dp0
        tstar = -1.0
        for j in range(nb):
            t = wk[oP + j]
            if t <= tprev:
                continue
            dp = -sb - t * ss
            for i in range(n):
                dp += wk[oW + i] * _clip(u[i] - t * wk[oV + i], lb[i], ub[i])
            if dp <= 0.0:
                tstar = tprev + dpprev * ((t - tprev) / (dpprev - dp))
                break
            tprev = t
            dpprev = dp
        if tstar < 0.0:
            tt = 2.0 * tprev + 1.0
            slope = ss
            for i in range(n):
                ut = u[i] - tt * wk[oV + i]
                if lb[i] < ut < ub[i]:
                    slope += wk[oW + i] * wk[oV + i]
            if not slope > 0.0:
                return _UNBOUNDED, it
            tstar = tprev + dpprev / slope
        for k in range(m):
            lam[k] += tstar * wk[oS + k]


@numba.njit(cache=True, error_model="numpy")
def _nw_size(m, n):
    """Float workspace of :func:`_dual_newton` (F, s, r2, λbest, M, L, w, v, breakpoints)."""
    return 4 * m + 2 * m * m + 4 * n


@numba.njit(cache=True, error_model="numpy")
def _prox_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, sinv_rel, maxouter, wk):
    """Proximal-point method on the dual (augmented Lagrangian), each step by :func:`_dual_newton`.

    For degenerate feasible problems (b on the boundary of A·box, as in stage 2 of the
    compromise), where the plain Newton matrix is singular at the solution. σ is set to
    1 / (sinv_rel · max diag(A P⁻¹ Aᵀ)). ``wk``: :func:`_nw_size` + m floats.
    Returns (code, iterations).
    """
    m, n = A.shape
    nw = _nw_size(m, n)
    lamc = wk[nw:nw + m]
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
        code, it = _dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, 0.1 * tol, lamc, sinv, wk, 0)
        total += it
        if _eq_res(A, b, x) <= tol:
            return _OK, total
        for k in range(m):
            lamc[k] = lam[k]
    return _MAXITER, total


# ---------------------------------------------------------------------------------------
# small dense least squares (Householder QR over caller-provided workspace)
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def _hqr(B, m, nc, perm, rdiag, vn, c, applyc, tolrel, pivot):
    """Householder QR (with column pivoting when ``pivot``) of the m×nc block B[:m, :nc].

    B Π = Q R: on return R's strict upper triangle is in B, its diagonal in ``rdiag``,
    the Householder vector of step j in B[j:m, j] with squared norm vn[j]
    (Q = H₀ ⋯ H_{k−1}, H_j = I − 2 v vᵀ/vᵀv), Π in ``perm`` (column j of R is column
    perm[j] of B). With ``applyc``, c ← Qᵀ c. Stops at the numerical rank k (a pivot norm
    ≤ ``tolrel``·|R₀₀|) and returns k. Nothing is allocated.
    """
    for j in range(nc):
        perm[j] = j
    kmax = min(m, nc)
    big = 0.0
    for j in range(kmax):
        if pivot:
            best = -1.0
            jb = j
            for l in range(j, nc):
                acc = 0.0
                for i in range(j, m):
                    acc += B[i, l] * B[i, l]
                if acc > best:
                    best = acc
                    jb = l
            if jb != j:
                for i in range(m):
                    t = B[i, j]
                    B[i, j] = B[i, jb]
                    B[i, jb] = t
                t2 = perm[j]
                perm[j] = perm[jb]
                perm[jb] = t2
        acc = 0.0
        for i in range(j, m):
            acc += B[i, j] * B[i, j]
        nrm = math.sqrt(acc)
        if j == 0:
            big = nrm
        if nrm == 0.0 or nrm <= tolrel * big:
            return j
        alpha = -nrm if B[j, j] >= 0.0 else nrm
        B[j, j] -= alpha
        vv = 0.0
        for i in range(j, m):
            vv += B[i, j] * B[i, j]
        vn[j] = vv
        for l in range(j + 1, nc):
            dot = 0.0
            for i in range(j, m):
                dot += B[i, j] * B[i, l]
            f = 2.0 * dot / vv
            for i in range(j, m):
                B[i, l] -= f * B[i, j]
        if applyc:
            dot = 0.0
            for i in range(j, m):
                dot += B[i, j] * c[i]
            f = 2.0 * dot / vv
            for i in range(j, m):
                c[i] -= f * B[i, j]
        rdiag[j] = alpha
    return kmax


@numba.njit(cache=True, error_model="numpy")
def _qmul(B, m, k, vn, y):
    """y ← Q y for the Q of :func:`_hqr` (k reflectors stored in B)."""
    for j in range(k - 1, -1, -1):
        dot = 0.0
        for i in range(j, m):
            dot += B[i, j] * y[i]
        f = 2.0 * dot / vn[j]
        for i in range(j, m):
            y[i] -= f * B[i, j]


@numba.njit(cache=True, error_model="numpy")
def _bv_size(m, n):
    """Float workspace of :func:`_bvls` / :func:`_stage2_fast`."""
    return 2 * m * n + 5 * m + 5 * n


@numba.njit(cache=True, error_model="numpy")
def _minnorm_lsq(A, idx, nf, r, p, wk, iw):
    """p[:nf] = A_F⁺ r, the minimum-norm least-squares solution on the columns idx[:nf].

    Pivoted Householder QR A_F Π = Q [R₁₁ R₁₂; 0 0] (rank k by |R_jj| > 1e-12 |R₀₀|, the
    rcond of the former LAPACK call); full column rank: back substitution; otherwise the
    minimum-norm solution of [R₁₁ R₁₂] Πᵀp = (Qᵀr)₁ through a QR of [R₁₁ R₁₂]ᵀ (complete
    orthogonal decomposition). Allocation-free; returns k.
    """
    m, n = A.shape
    B = wk[0:m * n].reshape((m, n))
    B2 = wk[m * n:2 * m * n].reshape((n, m))
    o = 2 * m * n
    c = wk[o:o + m]
    rd2 = wk[o + m:o + 2 * m]
    vn2 = wk[o + 2 * m:o + 3 * m]
    o += 3 * m
    rd = wk[o:o + n]
    vn = wk[o + n:o + 2 * n]
    w = wk[o + 2 * n:o + 3 * n]
    perm = iw[0:n]
    perm2 = iw[n:2 * n]
    for j in range(nf):
        col = idx[j]
        for k in range(m):
            B[k, j] = A[k, col]
    for k in range(m):
        c[k] = r[k]
    rank = _hqr(B, m, nf, perm, rd, vn, c, True, 1e-12, True)
    if rank == nf:
        for j in range(rank - 1, -1, -1):
            acc = c[j]
            for l in range(j + 1, rank):
                acc -= B[j, l] * w[l]
            w[j] = acc / rd[j]
        for j in range(nf):
            p[perm[j]] = w[j]
        return rank
    # B2 = [R11 R12]ᵀ (nf × rank), B2 = Q2 R2; solve R2ᵀ t = c[:rank], w = Q2 [t; 0]
    for i in range(rank):
        for l in range(nf):
            if l < i:
                B2[l, i] = 0.0
            elif l == i:
                B2[l, i] = rd[i]
            else:
                B2[l, i] = B[i, l]
    k2 = _hqr(B2, nf, rank, perm2, rd2, vn2, c, False, 0.0, False)
    for l in range(nf):
        w[l] = 0.0
    for i in range(k2):
        acc = c[i]
        for j in range(i):
            acc -= B2[j, i] * w[j]
        w[i] = acc / rd2[i]
    _qmul(B2, nf, k2, vn2, w)
    for j in range(nf):
        p[perm[j]] = w[j]
    return rank


@numba.njit(cache=True, error_model="numpy")
def _bvls(A, b, lb, ub, x, maxit, pat, guess, wk, iw, lapack):
    """Stage 1: x ∈ argmin_{lb≤x≤ub} ‖A x − b‖² by a primal active-set method (in place).

    Working set W = coordinates held at a bound; on the free set F the step is the
    minimum-norm least-squares correction p_F = A_F⁺ (b − A x) (:func:`_minnorm_lsq`,
    robust to rank-deficient A_F), shortened to stay in the box (the first blocking
    coordinate joins W). At a subproblem optimum the gradient g = Aᵀ(A x − b) is checked
    on W (g_i ≥ 0 at a lower bound, ≤ 0 at an upper one) and the most violating coordinate
    leaves W; its step then moves it strictly inwards.

    ``pat`` (int, n) is the working set in and out: −1 at lb, +1 at ub, 0 otherwise. With
    ``guess`` the method starts from it (x_i at the bound it names, the rest at clip(0));
    any start in the box gives the same minimum, a good guess (the previous control step's
    set) saves the iterations. On return ``pat`` holds the final set. ``wk``/``iw``: float
    :func:`_bv_size` and int 4n workspaces. With ``lapack`` the free-set solves go through
    LAPACK's SVD-based ``lstsq`` (rcond 1e-12) instead, which allocates: the legacy path
    for degenerate compromises (see :func:`_stage2_any`). Returns the number of
    iterations (−1: limit).
    """
    m, n = A.shape
    r = wk[0:m]
    anorm = wk[m:m + n]
    p = wk[m + n:m + 2 * n]
    lwk = wk[m + 2 * n:]
    idx = iw[0:n]
    free = iw[n:2 * n]
    liw = iw[2 * n:4 * n]
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += A[k, i] * A[k, i]
        anorm[i] = math.sqrt(acc)
        xi = _clip(0.0, lb[i], ub[i])
        if guess:
            if pat[i] < 0 and lb[i] > -np.inf:
                xi = lb[i]
            elif pat[i] > 0 and ub[i] < np.inf:
                xi = ub[i]
        x[i] = xi
        free[i] = 1 if (lb[i] < xi < ub[i] and anorm[i] > 0.0) else 0  # zero columns stay put
    it = 0
    result = -1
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
            if lapack:
                AF = np.empty((m, nf))
                for j in range(nf):
                    for k in range(m):
                        AF[k, j] = A[k, idx[j]]
                pl = np.linalg.lstsq(AF, r, 1e-12)[0]
                for j in range(nf):
                    p[j] = pl[j]
            else:
                _minnorm_lsq(A, idx, nf, r, p, lwk, liw)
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
                free[i] = 0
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
            result = it
            break
        free[jbest] = 1
    for i in range(n):
        if free[i] or not (x[i] <= lb[i] or x[i] >= ub[i]):
            pat[i] = 0
        elif x[i] <= lb[i]:
            pat[i] = -1
        else:
            pat[i] = 1
    return result


@numba.njit(cache=True, error_model="numpy")
def _stage2_fast(d, q, A, b, lb, ub, x1, lam, x, z, cert_tol, wk, iw):
    """Stage 2 in closed form when its solution keeps stage 1's bound set; True if certified.

    With r = b − A x₁ ≠ 0 the stage-1 optimality g = −Aᵀr (g_i ≥ 0 at lb, ≤ 0 at ub, = 0
    inside) makes every coordinate with g_i ≠ 0 sit at its bound in every stage-1
    minimiser. Guess that stage 2 keeps the bound coordinates W of x₁ where they are and the
    inside ones F inside: then x_F solves the equality-constrained QP
    min ½x_Fᵀ P_F x_F + q_Fᵀx_F s.t. A_F x_F = A_F x₁_F, i.e. with Ã = A_F P_F^{-1/2}
    (QR of Ãᵀ with pivoting, :func:`_hqr`, rank k, Q_k its first k columns):

        x_F = x₁_F − P_F^{-1/2} (I − Q_k Q_kᵀ) c,   c = P_F^{1/2} x₁_F + P_F^{-1/2} q_F,

    (x₁ itself when A_F has full column rank), and a multiplier y₀ of Ãᵀy₀ = −Q_kQ_kᵀc
    (back substitution on R₁₁); then y = y₀ − t r with the smallest t ≥ 0 that gives every
    bound coordinate the sign its bound requires (z_i = −(P x + q + Aᵀy)_i changes by
    t A_iᵀr, negative at lb, positive at ub): the dual ray of the stage-2 problem. Zero
    columns take x_i = clip(−q_i/d_i). Rejected when x_F leaves the box, when a sign fix
    would need a (near-)zero g_i (|g_i| < 1e-6 ‖A_i‖‖r‖: stage 1 not determined there),
    when A x moves off A x₁ beyond rounding, or when the KKT certificate of stage 2
    (b₂ = A x) exceeds ``cert_tol`` + the rounding floor; the caller then takes the
    general path, so a wrong guess costs time, never accuracy. λ, x, z out.
    """
    m, n = A.shape
    r = wk[0:m]
    b2 = wk[m:2 * m]
    v = wk[2 * m:3 * m]
    rd = wk[3 * m:4 * m]
    vn = wk[4 * m:5 * m]
    o = 5 * m
    c = wk[o:o + n]
    cc = wk[o + n:o + 2 * n]
    sq = wk[o + 2 * n:o + 3 * n]
    o += 3 * n
    B = wk[o:o + m * n].reshape((n, m))
    idx = iw[0:n]
    perm = iw[n:2 * n]
    rn = 0.0
    bn = 0.0
    for k in range(m):
        acc = b[k]
        acc2 = 0.0
        for i in range(n):
            acc -= A[k, i] * x1[i]
            acc2 += A[k, i] * x1[i]
        r[k] = acc
        b2[k] = acc2
        rn += acc * acc
        bn = max(bn, abs(acc2))
    rn = math.sqrt(rn)
    nf = 0
    for i in range(n):
        zero = True
        for k in range(m):
            if A[k, i] != 0.0:
                zero = False
                break
        if zero:
            x[i] = _clip(-q[i] / d[i], lb[i], ub[i])
            continue
        x[i] = x1[i]
        if lb[i] < x1[i] < ub[i]:
            idx[nf] = i
            nf += 1
    for k in range(m):
        lam[k] = 0.0
    if nf > 0:
        for j in range(nf):
            i = idx[j]
            s = math.sqrt(d[i])
            sq[j] = s
            for k in range(m):
                B[j, k] = A[k, i] / s
            c[j] = s * x1[i] + q[i] / s
            cc[j] = c[j]
        rank = _hqr(B, nf, m, perm, rd, vn, cc, True, 1e-10, True)
        # cc = Qᵀc; projection Q_k Q_kᵀ c onto range(Ãᵀ) into cc
        for j in range(rank, nf):
            cc[j] = 0.0
        for k in range(rank):
            v[k] = cc[k]
        _qmul(B, nf, rank, vn, cc)
        for j in range(nf):
            i = idx[j]
            xi = x1[i] - (c[j] - cc[j]) / sq[j]
            if not (lb[i] <= xi <= ub[i]):
                return False
            x[i] = xi
        # [R11 R12] Πᵀy = −(Qᵀc)_k: basic solution
        for j in range(rank - 1, -1, -1):
            acc = -v[j]
            for l in range(j + 1, rank):
                acc -= B[j, l] * v[l]
            v[j] = acc / rd[j]
        for j in range(rank):
            lam[perm[j]] = v[j]
    # A x must still be A x₁ (the null-space move is exact up to rounding)
    for k in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[k, i] * x[i]
        if abs(acc - b2[k]) > 1e-12 * (1.0 + bn):
            return False
        b2[k] = acc
    t = 0.0
    for i in range(n):
        if lb[i] < x[i] < ub[i] or lb[i] == ub[i]:
            continue
        ci = -(d[i] * x[i] + q[i])
        ai = 0.0
        an = 0.0
        for k in range(m):
            ci -= A[k, i] * lam[k]
            ai += A[k, i] * r[k]
            an += A[k, i] * A[k, i]
        # a sign fix needs a clearly signed stage-1 gradient (|g_i| ≥ 1e-6 ‖A_i‖‖r‖): a
        # (near-)zero g_i means the stage-1 minimiser is not unique in that direction
        thr = 1e-6 * math.sqrt(an) * rn
        if x[i] <= lb[i]:
            if ci > 0.0:  # need ci + t ai ≤ 0
                if not ai < -thr:
                    return False
                t = max(t, ci / -ai)
        elif ci < 0.0:  # at ub: need ci + t ai ≥ 0
            if not ai > thr:
                return False
            t = max(t, -ci / ai)
    for k in range(m):
        lam[k] -= t * r[k]
    for i in range(n):
        if lb[i] < x[i] < ub[i]:
            z[i] = 0.0
            continue
        acc = -(d[i] * x[i] + q[i])
        for k in range(m):
            acc -= A[k, i] * lam[k]
        # rounding may leave a zero-width sign error: the bound is active, clamp it
        if x[i] <= lb[i] and x[i] < ub[i]:
            acc = min(acc, 0.0)
        elif x[i] >= ub[i] and x[i] > lb[i]:
            acc = max(acc, 0.0)
        z[i] = acc
    cert = _cert_d(d, q, A, b2, lb, ub, x, lam, z)
    return cert <= cert_tol + _floor(d, q, A, x, lam)


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
def _diag(P, d):
    n = P.shape[0]
    for i in range(n):
        d[i] = P[i, i]


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
def _stage2(d, q, A, lb, ub, x1, lam, x, u, maxit, b2, wk):
    """Stage 2 of the compromise: the QP with b replaced by A x₁ (feasible by construction).

    Plain Newton from λ = 0, then (b₂ = A x₁ lies on the boundary of A·box, where the plain
    Newton matrix is singular at the solution) the proximal-point variant. λ, x, u out;
    ``b2`` (m) and ``wk`` (:func:`_nw_size` + m) are workspace. Returns (code,
    iterations); on failure x = x₁.
    """
    m, n = A.shape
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
    code, it = _dual_newton(d, q, A, b2, lb, ub, lam, x, u, maxit, tol2, lam, 0.0, wk, 0)
    if code != _OK:
        for k in range(m):
            lam[k] = 0.0
        code, it3 = _prox_newton(d, q, A, b2, lb, ub, lam, x, u, maxit, tol2, 1e-10, 20, wk)
        it += it3
    if code != _OK:
        for i in range(n):
            x[i] = x1[i]
    return code, it


@numba.njit(cache=True, error_model="numpy")
def _stage2_reduced(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, cert_tol, b2, nwk, bwk):
    """Stage 2 on the coordinates stage 1 leaves undetermined, then the dual ray; True if certified.

    Coordinates with a clearly signed stage-1 gradient (|g_i| ≥ 1e-6 ‖A_i‖‖r‖, g = −Aᵀr,
    r = b − A x₁) sit at their bound in every stage-1 minimiser, so they are pinned there
    (lb_i = ub_i = x₁_i) and stage 2 is solved by the dual Newton method (proximal
    variant if needed) on what is left: b₂ = A x₁ lies in the relative interior of the
    pinned problem's A·box in the usual case, so the multipliers stay moderate (the
    unpinned stage 2 has b₂ on the boundary of A·box and multipliers that grow without
    bound). Then λ ← λ − t r with the smallest t ≥ 0 that gives the pinned coordinates
    the sign of their bound (u_i moves by t A_iᵀr / d_i, outwards), x = clip(u(λ)) in the
    original box, z = P(u − x), and the stage-2 certificate decides.
    """
    m, n = A.shape
    r = bwk[0:m]
    lb2 = bwk[m:m + n]
    ub2 = bwk[m + n:m + 2 * n]
    pin = bwk[m + 2 * n:m + 3 * n]
    rn = 0.0
    bn = 0.0
    for k in range(m):
        acc = b[k]
        acc2 = 0.0
        for i in range(n):
            acc -= A[k, i] * x1[i]
            acc2 += A[k, i] * x1[i]
        r[k] = acc
        b2[k] = acc2
        rn += acc * acc
        bn = max(bn, abs(acc2))
    rn = math.sqrt(rn)
    for i in range(n):
        lb2[i] = lb[i]
        ub2[i] = ub[i]
        pin[i] = 0.0
        if lb[i] < x1[i] < ub[i] or lb[i] == ub[i]:
            continue
        ai = 0.0
        an = 0.0
        for k in range(m):
            ai += A[k, i] * r[k]
            an += A[k, i] * A[k, i]
        thr = 1e-6 * math.sqrt(an) * rn
        if x1[i] <= lb[i] and ai < -thr:
            lb2[i] = ub2[i] = lb[i]
            pin[i] = ai
        elif x1[i] >= ub[i] and ai > thr:
            lb2[i] = ub2[i] = ub[i]
            pin[i] = ai
    tol2 = 1e-13 * (1.0 + bn)
    for k in range(m):
        lam[k] = 0.0
    code, it = _dual_newton(d, q, A, b2, lb2, ub2, lam, x, u, maxit, tol2, lam, 0.0, nwk, 0)
    if code != _OK:
        for k in range(m):
            lam[k] = 0.0
        code, it3 = _prox_newton(d, q, A, b2, lb2, ub2, lam, x, u, maxit, tol2, 1e-10, 20, nwk)
    if code != _OK:
        return False
    t = 0.0
    for i in range(n):
        ai = pin[i]
        if ai < 0.0 and u[i] > lb[i]:      # pinned at lb: need u_i + t ai/d_i ≤ lb_i
            t = max(t, (u[i] - lb[i]) * d[i] / -ai)
        elif ai > 0.0 and u[i] < ub[i]:    # pinned at ub: need u_i + t ai/d_i ≥ ub_i
            t = max(t, (ub[i] - u[i]) * d[i] / ai)
    if t > 0.0:
        for k in range(m):
            lam[k] -= t * r[k]
    _primal(d, q, A, lb, ub, lam, x, u)
    for i in range(n):
        z[i] = d[i] * (u[i] - x[i])
    cert = _cert_d(d, q, A, b2, lb, ub, x, lam, z)
    return cert <= cert_tol + _floor(d, q, A, x, lam)


@numba.njit(cache=True, error_model="numpy")
def _stage2_any(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, b2, nwk, bwk, biw, pat, it1):
    """Stage 2 of the compromise, cheapest certified way first; λ, x, u, z out.

    1. :func:`_stage2_fast` (x₁ is the only stage-2 point), 2. :func:`_stage2_reduced`,
    each accepted only with a certificate of stage 2 to 1e-10 and moderate multipliers
    (rounding floor of the certificate ≤ 1e-10): then the stage-2 solution is well
    conditioned and does not depend on which stage-1 minimiser x₁ is. 3. Otherwise the
    step is degenerate (near-dependent inside columns, zero stage-1 gradients at bounds,
    b₂ on the boundary of A·box with multipliers that grow without bound): its stage-2
    solution can move with b₂ = A x₁ at the rounding level, so the legacy path is taken,
    x₁ from a cold LAPACK-based :func:`_bvls` and the general :func:`_stage2`, whose
    rounding is the one of the recorded fallback steps. Returns (code, iterations,
    r1 = ‖A x₁ − b‖∞, it1 = stage-1 iterations of the x₁ used, −1: limit).
    """
    m, n = A.shape
    if _stage2_fast(d, q, A, b, lb, ub, x1, lam, x, z, 1e-10, bwk, biw):
        if _floor(d, q, A, x, lam) <= 1e-10:
            return _OK, 1, _eq_res(A, b, x1), it1
    if _stage2_reduced(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, 1e-10, b2, nwk, bwk):
        if _floor(d, q, A, x, lam) <= 1e-10:
            return _OK, 2, _eq_res(A, b, x1), it1
    it1 = _bvls(A, b, lb, ub, x1, 20 * n + 50, pat, False, bwk, biw, True)
    code, it2 = _stage2(d, q, A, lb, ub, x1, lam, x, u, maxit, b2, nwk)
    for i in range(n):
        z[i] = d[i] * (u[i] - x[i])
    return code, max(it1, 0) + it2, _eq_res(A, b, x1), it1


@numba.njit(cache=True, error_model="numpy")
def _ws_sizes(m, n):
    """Float workspace size of :func:`_solve_core` / :func:`_lexls` for A of shape m×n.

    d, u, x₁ (3n), b₂ (m), Newton + proximal (:func:`_nw_size` + m), stage 1/2 least
    squares (:func:`_bv_size`).
    """
    return 3 * n + 2 * m + _nw_size(m, n) + _bv_size(m, n)


@numba.njit(cache=True, error_model="numpy")
def _lexls(d, q, A, b, lb, ub, lam, x, u, z, maxit, wk):
    """Least-squares compromise: stage 1 (:func:`_bvls`, cold), then :func:`_stage2_any`.

    λ (in/out) is the stage-2 multiplier, z its box multiplier. Returns (code of stage 2,
    iterations, stage-1 residual ‖A x₁ − b‖∞, stage-1 success flag).
    """
    m, n = A.shape
    x1 = wk[2 * n:3 * n]
    b2 = wk[3 * n:3 * n + m]
    o = 3 * n + m
    nwk = wk[o:o + _nw_size(m, n) + m]
    bwk = wk[o + _nw_size(m, n) + m:]
    pat = np.zeros(n)
    biw = np.empty(4 * n, dtype=np.int64)
    it1 = _bvls(A, b, lb, ub, x1, 20 * n + 50, pat, False, bwk, biw, False)
    r1 = _eq_res(A, b, x1)
    code, it2, r1, it1 = _stage2_any(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, b2, nwk, bwk,
                                     biw, pat, it1)
    # BVLS may stop on its iteration cap while cycling at a degenerate vertex; a zero
    # residual is the global minimum of stage 1 all the same.
    bmax = 0.0
    for k in range(m):
        bmax = max(bmax, abs(b[k]))
    ok1 = it1 >= 0 or r1 <= 1e-13 * (1.0 + bmax)
    return code, max(it1, 0) + it2, r1, ok1


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
def _cert_ok(d, q, A, b, lb, ub, out, cert_tol):
    """(:func:`_cert_d`, whether it is ≤ cert_tol + :func:`_floor`) in one pass (hot path),
    at (x, y, z) = (out[:n], out[n:n+m], out[n+m:]) (indexed: views cost reference counts)."""
    m, n = A.shape
    worst = 0.0
    sc = 0.0
    oz = n + m
    for i in range(n):
        xi = out[i]
        dx = d[i] * xi
        acc = dx + q[i] + out[oz + i]
        mag = abs(dx) + abs(q[i])
        for k in range(m):
            t = A[k, i] * out[n + k]
            acc += t
            mag += abs(t)
        sc = max(sc, mag)
        worst = max(worst, abs(acc))
        worst = max(worst, lb[i] - xi, xi - ub[i])
        zi = out[oz + i]
        if zi > 0.0:
            if ub[i] == np.inf:
                worst = max(worst, zi)
            else:
                worst = max(worst, zi * min(1.0, abs(ub[i] - xi)))
        elif zi < 0.0:
            if lb[i] == -np.inf:
                worst = max(worst, -zi)
            else:
                worst = max(worst, -zi * min(1.0, abs(xi - lb[i])))
    for k in range(m):
        acc = -b[k]
        for i in range(n):
            acc += A[k, i] * out[i]
        worst = max(worst, abs(acc))
    return worst, worst <= cert_tol + 64.0 * 2.220446049250313e-16 * sc


@numba.njit(cache=True, error_model="numpy")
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
_HDR = 9  # header length of _solve's workspace
_ST_OPTIMAL = 0
_ST_INFEASIBLE = 1
_ST_INACCURATE = 2


@numba.njit(cache=True, error_model="numpy")
def _solve_core(P, q, A, b, lb, ub, lam, out, maxit, tol_rel, warm, cert_tol, feas_tol, wks, ost):
    """One backend step. Writes [x, y, z_box] into ``out`` (length 2n + m); λ in/out.

    ``wks[ost:]``: the stage-1 state st (n + 1 floats: st[:n] the last stage-1 working
    set, wks[ost + n] = 1 when the previous step was infeasible), then the float workspace wk of
    :func:`_ws_sizes` entries; both are kept by the backend between steps (nothing is
    allocated on the feasible path; the compromise allocates one small int array).

    0. Previous step infeasible (and ``warm``): stage 1 first, from the previous working
       set (infeasible steps come in runs, and one run has a slowly moving working set);
       ‖A x₁ − b‖∞ > feas_tol → infeasible, the compromise is returned (stage 2 from x₁,
       :func:`_stage2_any`), no Newton needed.
    1. Newton from the previous λ (``warm``) or 0; done when the certificate holds.
    2. Otherwise stage 1 of the compromise decides (unless 0. did): ‖A x₁ − b‖∞ > feas_tol
       → infeasible, return the compromise (stage 2 from x₁).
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
        wks[ost + n] = 0.0
        return -bad, 0, 0.0, 0.0, False
    x = out[:n]
    ow = ost + n + 1  # the float workspace wk
    d = wks[ow:ow + n]
    u = wks[ow + n:ow + 2 * n]
    o = ow + 3 * n + m
    nw = _nw_size(m, n)
    _diag(P, d)
    bn = 0.0
    for k in range(m):
        bn = max(bn, abs(b[k]))
    tol = tol_rel * (1.0 + bn)
    if not warm:
        for k in range(m):
            lam[k] = 0.0
        wks[ost + n] = 0.0
    it = 0
    it1 = 0
    r1 = 0.0
    have1 = False
    if wks[ost + n] == 1.0:
        y = out[n:n + m]
        z = out[n + m:]
        x1 = wks[ow + 2 * n:ow + 3 * n]
        b2 = wks[ow + 3 * n:ow + 3 * n + m]
        nwk = wks[o:o + nw + m]
        bwk = wks[o + nw + m:]
        pat = wks[ost:ost + n]
        biw = np.empty(4 * n, dtype=np.int64)
        it1 = _bvls(A, b, lb, ub, x1, 20 * n + 50, pat, True, bwk, biw, False)
        it += max(it1, 0)
        r1 = _eq_res(A, b, x1)
        have1 = it1 >= 0
        if have1 and r1 > feas_tol:
            code, it2, r1, it1 = _stage2_any(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, b2, nwk,
                                             bwk, biw, pat, it1)
            for k in range(m):
                y[k] = lam[k]
            cert = _cert_d(d, q, A, b, lb, ub, x, y, z)
            return _ST_INFEASIBLE, it + it2, r1, cert, True
        wks[ost + n] = 0.0
    code, itn = _dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lam, 0.0, wks, o)
    it += itn
    status = _ST_INACCURATE
    fallback = False
    if code == _OK:
        for k in range(m):
            out[n + k] = lam[k]
        for i in range(n):
            out[n + m + i] = d[i] * (u[i] - x[i])
        cert, ok = _cert_ok(d, q, A, b, lb, ub, out, cert_tol)
        if ok:
            return _ST_OPTIMAL, it, r1, cert, fallback
    fallback = True
    y = out[n:n + m]
    z = out[n + m:]
    x1 = wks[ow + 2 * n:ow + 3 * n]
    b2 = wks[ow + 3 * n:ow + 3 * n + m]
    nwk = wks[o:o + nw + m]
    bwk = wks[o + nw + m:]
    pat = wks[ost:ost + n]
    biw = np.empty(4 * n, dtype=np.int64)
    if not have1:
        it1 = _bvls(A, b, lb, ub, x1, 20 * n + 50, pat, False, bwk, biw, False)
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
                code, it2 = _dual_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, lam, 0.0, wks, o)
            else:
                code, it2 = _prox_newton(d, q, A, b, lb, ub, lam, x, u, maxit, tol, 1e-10, 20, nwk)
            it += it2
            if code == _OK:
                for k in range(m):
                    y[k] = lam[k]
                for i in range(n):
                    z[i] = d[i] * (u[i] - x[i])
                cert = _cert_d(d, q, A, b, lb, ub, x, y, z)
                if cert <= cert_tol + _floor(d, q, A, x, y):
                    return _ST_OPTIMAL, it, r1, cert, fallback
    code, it2, r1, it1 = _stage2_any(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, b2, nwk, bwk,
                                     biw, pat, it1)
    it += it2
    for k in range(m):
        y[k] = lam[k]
    cert = _cert_d(d, q, A, b, lb, ub, x, y, z)
    if r1 > feas_tol and it1 >= 0:
        status = _ST_INFEASIBLE
        wks[ost + n] = 1.0 if warm else 0.0
    elif cert <= cert_tol + _floor(d, q, A, x, y):
        status = _ST_OPTIMAL
    return status, it, r1, cert, fallback


@numba.njit(cache=True, error_model="numpy")
def _solve(P, q, A, b, lb, ub, out, wk):
    """One backend step (:func:`_solve_core`) with everything but the data in ``wk``.

    ``wk`` = [header (``_HDR`` floats) | λ (m) | stage-1 state (n + 1) | workspace]; the
    header holds the settings (max_iter, tol, warm_start, cert_tol, feas_tol) on entry and
    (iterations, r1, certificate, fallback) on exit, so that the call unboxes eight arrays
    and returns one int (the call overhead is a good part of a warm step). Returns the
    status code of :func:`_solve_core`.
    """
    m, n = A.shape
    lam = wk[_HDR:_HDR + m]
    status, it, r1, cert, fb = _solve_core(P, q, A, b, lb, ub, lam, out, int(wk[0]), wk[1],
                                           wk[2] != 0.0, wk[3], wk[4], wk, _HDR + m)
    if fb:
        for k in range(m):
            if not abs(lam[k]) < np.inf:
                for l in range(m):
                    lam[l] = 0.0
                break
    wk[5] = it
    wk[6] = r1
    wk[7] = cert
    wk[8] = 1.0 if fb else 0.0
    return status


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
    z = np.empty(n)
    wk = np.zeros(_ws_sizes(m, n))
    try:
        code, it, r1, ok1 = _lexls(d, q, A, b, lb, ub, lam, x, u, z, 100, wk)
    except Exception as exc:  # pragma: no cover - numba errors on unexpected input
        return _error(n, m, f"least-squares core failed: {exc}", t0)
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
        self._head = np.array([int(self.settings["max_iter"]), float(self.settings["tol"]),
                               1.0 if self.settings["warm_start"] else 0.0,
                               float(self.settings["cert_tol"]), float(self.settings["feas_tol"])])
        self._key: tuple | None = None
        self._core = None
        self._wshape: tuple[int, int] | None = None
        self._wk: np.ndarray | None = None   # [header | λ | stage-1 state | workspace]

    @property
    def _lam(self) -> np.ndarray | None:
        """The warm-start multiplier λ (a view into the workspace), None before any step."""
        if self._wk is None:
            return None
        return self._wk[_HDR:_HDR + self._wshape[0]]

    def reset(self) -> None:
        """Forget the warm start (multiplier λ and the stage-1 working set)."""
        if self._wk is not None:
            self._wk[_HDR:_HDR + self._wshape[0] + self._wshape[1] + 1] = 0.0

    def _workspace(self, m: int, n: int) -> None:
        wk = np.zeros(_HDR + m + n + 1 + _ws_sizes(m, n))
        wk[:5] = self._head
        self._wk = wk
        self._wshape = (m, n)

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
            if self._wshape != A.shape:
                self._workspace(*A.shape)
            self._core = None  # set after this step's (dispatched) call
            setup_pending = True
            setup = time.perf_counter_ns() - t0
        else:
            setup_pending = False
        m, n = self._wshape
        wk = self._wk
        out = np.empty(2 * n + m)
        core = self._core if self._key is not None else None
        t1 = time.perf_counter_ns()
        try:
            if core is not None:
                st = core(P, q, A, b, lb, ub, out, wk)
            else:
                st = _solve(P, q, A, b, lb, ub, out, wk)
        except Exception as exc:  # pragma: no cover - numba errors on unexpected input
            self._key = None
            self._wshape = None
            return _error(n, m, f"reference core failed: {exc}", t0)
        ns = time.perf_counter_ns() - t1
        if setup_pending and self._key is not None:
            self._core = _entry_point((P, q, A, b, lb, ub, out, wk))
        if st < 0:
            self._key = None
            return _error(n, m, _CHECK_MESSAGES[-st], t0)
        it, r1, cert, fb = wk[5:9].tolist()
        if fb:
            info = {"fallback": True, "kkt": cert, "stage1_residual": r1}
        else:
            info = {"fallback": False, "kkt": cert}
        # positional: (x, status, iterations, y, z_box, solve_ns, setup_ns, info) — cheaper
        return StepSolution(out[:n], _STATUS[st], int(it), out[n:n + m], out[n + m:], ns, setup, info)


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
