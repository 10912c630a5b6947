"""The least-squares compromise of the step QP (3.10) when the equality misses the box.

    stage 1:  x₁ ∈ argmin_{lb≤x≤ub} ‖A x − b‖²                (bounded-variable least squares)
    stage 2:  min ½xᵀPx + qᵀx  s.t.  A x = A x₁, lb ≤ x ≤ ub     (the QP above, feasible)

All stage-1 minimisers share A x₁ (the projection of b onto the polytope A·box is unique), so
stage 2 picks the QP-optimal one among them; for P = 2I, q = 0 it is the minimum-norm ω among
the best-effort ones. Stage 1 (:func:`bvls`) is a primal active-set method with
minimum-norm free-set steps (:func:`.householder.minnorm_lsq`). Stage 2 (:func:`stage2`) is
tried cheapest certified way first: in closed form (:func:`stage2_closed_form`), then on the
coordinates stage 1 leaves undetermined (:func:`stage2_pinned`), each accepted with its KKT
certificate and moderate multipliers; otherwise (a degenerate compromise) x₁ is recomputed
cold and stage 2 solved by the dual Newton method on A x = A x₁ (:func:`stage2_newton`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..check import residuals
from .certificate import kkt_residuals
from .dual_newton import clip, dual_newton, primal, prox_newton
from .householder import hqr, minnorm_lsq, qmul
from .workspace import (BV_ANORM, BV_P, BV_R, DIAG, I_FREE, I_IDX, I_PERM, KKT_PARTS, LAM, N_INT, PATTERN,
                        PIN_G, PIN_LB, PIN_UB, PRIMAL_U, S2_B, S2_B2, S2_C, S2_CC, S2_R,
                        S2_RDIAG, S2_SQRT_D, S2_V, S2_VNORM, SOLVED, STAGE1_X, STAGE2_B, X, Z)

#: stage-2 certificate tolerance of the closed-form and pinned paths, and their cap on the
#: rounding floor (moderate multipliers)
STAGE2_TOL = 1e-10


@njit(cache=True)
def _stage1_residual(A, b, x1, r, b2):
    """r ← b − A x₁ and b₂ ← A x₁ (the stage-2 right-hand side); returns (‖r‖₂, ‖b₂‖∞)."""
    m, n = A.shape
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
    return math.sqrt(rn), bn


@njit(cache=True, error_model="numpy")
def bvls(A, b, lb, ub, x, maxit, pat, guess, vec, mat, iw):
    """Stage 1: x ← a minimiser of ‖A x − b‖² over lb ≤ x ≤ ub (primal active set).

    Working set W = coordinates held at a bound; on the free set F the step is the
    minimum-norm correction p_F = A_F⁺(b − A x), shortened to stay in the box (the first
    blocking coordinate joins W). At a subproblem optimum the gradient g = Aᵀ(A x − b) is
    checked on W (g_i ≥ 0 at lb, ≤ 0 at ub) and the most violating coordinate leaves W.
    ``pat`` (n) is the working set in and out (−1 at lb, +1 at ub, 0 free); with ``guess``
    the method starts from it, else from clip(0). Returns the iterations (−1: limit).
    """
    m, n = A.shape
    r = vec[BV_R]
    anorm = vec[BV_ANORM]
    p = vec[BV_P]
    idx = iw[I_IDX]
    free = iw[I_FREE]
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += A[k, i] * A[k, i]
        anorm[i] = math.sqrt(acc)
        xi = clip(0.0, lb[i], ub[i])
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
            minnorm_lsq(A, idx, nf, r, p, vec, mat, iw)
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
                x[i] = clip(x[i] + alpha * p[j], lb[i], ub[i])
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


@njit(cache=True, error_model="numpy")
def _stage2_accept(d, q, A, b2, lb, ub, x, y, z, vec):
    """The stage-2 certificate (b₂ = A x) within STAGE2_TOL + its dual floor, the floor
    itself ≤ STAGE2_TOL (moderate multipliers)."""
    worst, dual_floor, _ = kkt_residuals(d, q, A, b2, lb, ub, x, y, z, vec[KKT_PARTS])
    return worst <= STAGE2_TOL + dual_floor and dual_floor <= STAGE2_TOL


@njit(cache=True, error_model="numpy")
def stage2_closed_form(d, q, A, b, lb, ub, x1, lam, x, z, vec, mat, iw):
    """Stage 2 when its solution keeps stage 1's bound set; True if certified.

    With r = b − A x₁ ≠ 0, stage-1 optimality g = −Aᵀr (g_i ≥ 0 at lb, ≤ 0 at ub, = 0
    inside) puts every coordinate with g_i ≠ 0 at its bound in every stage-1 minimiser.
    Guess that stage 2 keeps the bound coordinates W of x₁ and the inside ones F inside:
    x_F solves min ½x_FᵀP_Fx_F + q_Fᵀx_F s.t. A_F x_F = A_F x₁_F, i.e. with
    Ã = A_F P_F^{-1/2} (pivoted QR of Ãᵀ, rank k, Q_k its first k columns)

        x_F = x₁_F − P_F^{-1/2} (I − Q_k Q_kᵀ) c,   c = P_F^{1/2} x₁_F + P_F^{-1/2} q_F,

    a multiplier y₀ of Ãᵀy₀ = −Q_kQ_kᵀc, then y = y₀ − t r with the smallest t ≥ 0 that
    gives every bound coordinate the sign its bound requires (the dual ray of stage 2).
    Zero columns take x_i = clip(−q_i/d_i). Rejected when x_F leaves the box, when a sign fix
    needs a (near-)zero g_i (|g_i| < 1e-6 ‖A_i‖‖r‖), when A x moves off A x₁ beyond
    rounding, or by :func:`_stage2_accept`. λ, x, z out.
    """
    m, n = A.shape
    r = vec[S2_R]
    b2 = vec[S2_B2]
    v = vec[S2_V]
    rd = vec[S2_RDIAG]
    vn = vec[S2_VNORM]
    c = vec[S2_C]
    cc = vec[S2_CC]
    sq = vec[S2_SQRT_D]
    B = mat[S2_B]
    idx = iw[I_IDX]
    perm = iw[I_PERM]
    rn, bn = _stage1_residual(A, b, x1, r, b2)
    nf = 0
    for i in range(n):
        zero = True
        for k in range(m):
            if A[k, i] != 0.0:
                zero = False
                break
        if zero:
            x[i] = clip(-q[i] / d[i], lb[i], ub[i])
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
        rank = hqr(B, nf, m, perm, rd, vn, cc, True, 1e-10, True)
        # cc = Qᵀc; the projection Q_k Q_kᵀ c onto range(Ãᵀ) into cc
        for j in range(rank, nf):
            cc[j] = 0.0
        for k in range(rank):
            v[k] = cc[k]
        qmul(B, nf, rank, vn, cc)
        for j in range(nf):
            i = idx[j]
            xi = x1[i] - (c[j] - cc[j]) / sq[j]
            if not (lb[i] <= xi <= ub[i]):
                return False
            x[i] = xi
        # [R11 R12] Πᵀy = −(Qᵀc)_k: basic solution
        for j in range(rank - 1, -1, -1):
            acc = -v[j]
            for col in range(j + 1, rank):
                acc -= B[j, col] * v[col]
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
    return _stage2_accept(d, q, A, b2, lb, ub, x, lam, z, vec)


@njit(cache=True, error_model="numpy")
def stage2_pinned(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, vec, mat):
    """Stage 2 on the coordinates stage 1 leaves undetermined, then the dual ray; True if
    certified.

    Coordinates with a clearly signed stage-1 gradient (|g_i| ≥ 1e-6 ‖A_i‖‖r‖) sit at their
    bound in every stage-1 minimiser: they are pinned (lb_i = ub_i = x₁_i) and stage 2 is
    solved by :func:`.dual_newton.dual_newton` (proximal variant if needed) on the rest, where
    b₂ = A x₁ is usually interior to the pinned A·box (moderate multipliers). Then
    λ ← λ − t r with the smallest t ≥ 0 that gives the pinned coordinates their bound's
    sign, x = clip(u(λ)) in the original box, z = P(u − x), and :func:`_stage2_accept`.
    """
    m, n = A.shape
    r = vec[S2_R]
    b2 = vec[STAGE2_B]
    lb2 = vec[PIN_LB]
    ub2 = vec[PIN_UB]
    pin = vec[PIN_G]
    rn, bn = _stage1_residual(A, b, x1, r, b2)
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
    code, it = dual_newton(d, q, A, b2, lb2, ub2, lam, x, u, maxit, tol2, lam, 0.0, vec, mat)
    if code != SOLVED:
        for k in range(m):
            lam[k] = 0.0
        code, it3 = prox_newton(d, q, A, b2, lb2, ub2, lam, x, u, maxit, tol2, 1e-10, 20, vec, mat)
    if code != SOLVED:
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
    primal(d, q, A, lb, ub, lam, x, u)
    for i in range(n):
        z[i] = d[i] * (u[i] - x[i])
    return _stage2_accept(d, q, A, b2, lb, ub, x, lam, z, vec)


@njit(cache=True, error_model="numpy")
def stage2_newton(d, q, A, lb, ub, x1, lam, x, u, z, maxit, vec, mat):
    """Stage 2 by the dual Newton method on A x = b₂ = A x₁ (feasible by construction).

    Plain Newton from λ = 0, then the proximal-point variant (b₂ lies on the boundary of
    A·box, where the plain Newton matrix is singular at the solution). λ, x, u, z out;
    returns (code, iterations); on failure x = x₁.
    """
    m, n = A.shape
    b2 = vec[STAGE2_B]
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
    code, it = dual_newton(d, q, A, b2, lb, ub, lam, x, u, maxit, tol2, lam, 0.0, vec, mat)
    if code != SOLVED:
        for k in range(m):
            lam[k] = 0.0
        code, it3 = prox_newton(d, q, A, b2, lb, ub, lam, x, u, maxit, tol2, 1e-10, 20, vec, mat)
        it += it3
    if code != SOLVED:
        for i in range(n):
            x[i] = x1[i]
    for i in range(n):
        z[i] = d[i] * (u[i] - x[i])
    return code, it


@njit(cache=True, error_model="numpy")
def stage2(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, it1, pat, vec, mat, iw):
    """Stage 2 from x₁, cheapest certified way first (module docstring); λ, x, u, z out.

    Returns (code, iterations, ‖A x₁ − b‖∞, stage-1 iterations of the x₁ used (−1: limit)).
    """
    m, n = A.shape
    if stage2_closed_form(d, q, A, b, lb, ub, x1, lam, x, z, vec, mat, iw):
        return SOLVED, 1, residuals(A, b, lb, ub, x1)[0], it1
    if stage2_pinned(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, vec, mat):
        return SOLVED, 2, residuals(A, b, lb, ub, x1)[0], it1
    # degenerate compromise: x₁ recomputed cold (independent of the warm-start history)
    it1 = bvls(A, b, lb, ub, x1, 20 * n + 50, pat, False, vec, mat, iw)
    code, it2 = stage2_newton(d, q, A, lb, ub, x1, lam, x, u, z, maxit, vec, mat)
    return code, max(it1, 0) + it2, residuals(A, b, lb, ub, x1)[0], it1


@njit(cache=True, error_model="numpy")
def compromise(P, q, A, b, lb, ub, maxit, vec, mat):
    """The compromise (stage 1 cold, then :func:`stage2`) into vec[X], vec[LAM], vec[Z].

    Returns (code, iterations, ‖A x₁ − b‖∞, stage-1 success, stage-2 KKT max at b₂ = A x).
    """
    m, n = A.shape
    d = vec[DIAG]
    for i in range(n):
        d[i] = P[i, i]
    x1 = vec[STAGE1_X]
    lam = vec[LAM]
    x = vec[X]
    z = vec[Z]
    u = vec[PRIMAL_U]
    pat = vec[PATTERN]
    iw = np.empty((N_INT, n), dtype=np.int64)
    it1 = bvls(A, b, lb, ub, x1, 20 * n + 50, pat, False, vec, mat, iw)
    code, it2, r1, it1 = stage2(d, q, A, b, lb, ub, x1, lam, x, u, z, maxit, it1, pat, vec, mat,
                                iw)
    # BVLS may stop on its iteration cap while cycling at a degenerate vertex; a zero
    # residual is the global minimum of stage 1 all the same
    bmax = 0.0
    for k in range(m):
        bmax = max(bmax, abs(b[k]))
    ok1 = it1 >= 0 or r1 <= 1e-13 * (1.0 + bmax)
    b2 = vec[STAGE2_B]
    for k in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[k, i] * x[i]
        b2[k] = acc
    kkt, _, _ = kkt_residuals(d, q, A, b2, lb, ub, x, lam, z, vec[KKT_PARTS])
    return code, max(it1, 0) + it2, r1, ok1, kkt
