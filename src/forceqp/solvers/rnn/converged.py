"""The network (*) run to its fixed point in pseudo-time: the ``rnn-converged`` kernel.

The fixed point of (3.11a,b) does not depend on ε (Theorem 3.1), so the network is run in
pseudo-time τ = t/ε with a large step Δτ (``pseudo_step``). With ``precondition`` the λ
equation ε λ̇ = Ax − b is replaced by

    ε λ̇ = M (A x − b),      M = (A D⁻¹ Aᵀ + δI)⁻¹,

the chapter's network for the equivalent constraint M^{1/2}A x = M^{1/2}b (same fixed point;
Theorem 3.1 applies to it). It makes every singular value of M^{1/2}AD^{-1/2} ≤ 1, removing the
slow mode ε/σ² of a near-singular Ĵ. δ = 1e-12·max(tr K/m, 1) (raised ×100 until K + δI has a
Cholesky factor) only slows the flow (M ≼ K⁻¹), never destabilises it.

Sub-step (exponential Euler in τ, λ with the new x):

    x ← π + (x − π) e^{−Δτ},     λ ← λ + Δτ M (A x − b),       π = π(λ).

Stop when the KKT residual max(‖Ax − b‖∞, box violation, ‖x − π(λ)‖∞) ≤ ``tol`` (tested every
``check_every`` sub-steps), or when the Farkas certificate with d = −M(Ax − b),

    dᵀb − max_{x∈Ω} dᵀAx > 1e-9 ‖d‖₂ (1 + ‖b‖∞),

proves b ∉ A(Ω) (infeasible), or after ``max_substeps`` (iteration limit). The carried state is
the warm start, first clipped into the new box (a non-finite entry restarts from 0).
"""

from __future__ import annotations

import math

from numba import njit

from ..check import value_defect
from .network import (
    INFEASIBLE,
    ITERATION_LIMIT,
    OK,
    PRECONDITIONER_FAILED,
    STATE_NOT_FINITE,
    box_hull,
    clip_into_box,
    finish,
    prepare,
    project,
)
from .workspace import DINV, LSTAGE, PI, QH, RATE, XOLD


@njit(cache=True)
def cholesky(K, L):  # pragma: no cover - compiled
    """L Lᵀ = K (L lower triangular); False on a non-positive pivot."""
    m = K.shape[0]
    for j in range(m):
        s = K[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            t = K[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def cholesky_solve(L, v, tmp):  # pragma: no cover - compiled
    """v ← (L Lᵀ)⁻¹ v in place (forward then back substitution; tmp: scratch)."""
    m = v.shape[0]
    for i in range(m):
        s = v[i]
        for k in range(i):
            s -= L[i, k] * tmp[k]
        tmp[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = tmp[i]
        for k in range(i + 1, m):
            s -= L[k, i] * v[k]
        v[i] = s / L[i, i]


@njit(cache=True)
def preconditioner(A, dinv, K, L):  # pragma: no cover - compiled
    """K = A D⁻¹ Aᵀ + δI and its Cholesky factor L (module docstring); False if none found."""
    m = A.shape[0]
    n = A.shape[1]
    tr = 0.0
    for k in range(m):
        for j in range(m):
            s = 0.0
            for i in range(n):
                s += A[k, i] * dinv[i] * A[j, i]
            K[k, j] = s
        tr += K[k, k]
    reg = 1e-12 * max(tr / m, 1.0)
    for _ in range(20):
        for k in range(m):
            K[k, k] += reg
        if cholesky(K, L):
            return True
        reg *= 100.0
    return False


@njit(cache=True)
def farkas_infeasible(A, b, lb, ub, d_neg, bmax):  # pragma: no cover - compiled
    """True when d = −``d_neg`` certifies b ∉ A(Ω): dᵀb − max_{x∈Ω} dᵀAx > 1e-9‖d‖₂(1 + ‖b‖∞)."""
    m = A.shape[0]
    n = A.shape[1]
    dn = 0.0
    db = 0.0
    for k in range(m):
        dn += d_neg[k] * d_neg[k]
        db -= d_neg[k] * b[k]
    if not dn > 0.0:
        return False
    sup = 0.0
    for i in range(n):
        s = 0.0
        for k in range(m):
            s -= A[k, i] * d_neg[k]
        if s > 0.0:
            sup += s * ub[i]
        elif s < 0.0:
            sup += s * lb[i]
    return db - sup > 1e-9 * math.sqrt(dn) * (1.0 + bmax)


@njit(cache=True)
def converge(P, q, A, b, lb, ub, x, lam, max_sub, dtau, precond, tol, check_every,
             vn, vm, K, L, y, z, out, iterations):  # pragma: no cover - compiled
    """Run the (preconditioned) network in pseudo-time to its fixed point (module docstring).

    Returns the problem's value defect (1..5, state untouched), ``OK`` (converged),
    ``ITERATION_LIMIT``, ``INFEASIBLE``, ``STATE_NOT_FINITE`` or ``PRECONDITIONER_FAILED``;
    ``iterations[0]`` = sub-steps done.
    """
    code = value_defect(P, q, A, b, lb, ub)
    if code != OK:
        return code
    dinv, qh, pi, xold = vn[DINV], vn[QH], vn[PI], vn[XOLD]
    dl, tmp = vm[RATE], vm[LSTAGE]
    prepare(P, q, dinv, qh)
    n = x.shape[0]
    m = lam.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            x[i] = 0.0
    clip_into_box(x, lb, ub)
    for k in range(m):
        if not math.isfinite(lam[k]):
            lam[k] = 0.0
    if precond and m > 0:
        if not preconditioner(A, dinv, K, L):
            return PRECONDITIONER_FAILED
    bmax = 0.0
    for k in range(m):
        if abs(b[k]) > bmax:
            bmax = abs(b[k])
    e = math.exp(-dtau)
    status = ITERATION_LIMIT
    it = 0
    while it < max_sub:
        it += 1
        project(A, lam, dinv, qh, lb, ub, pi)
        for i in range(n):
            xold[i] = x[i]
            x[i] = pi[i] + (x[i] - pi[i]) * e
        box_hull(x, xold, lb, ub)
        eq = 0.0
        for k in range(m):
            s = -b[k]
            for i in range(n):
                s += A[k, i] * x[i]
            dl[k] = s
            if abs(s) > eq:
                eq = abs(s)
        if precond and m > 0:
            cholesky_solve(L, dl, tmp)
        for k in range(m):
            lam[k] += dtau * dl[k]
        if it % check_every == 0 or it == max_sub:
            project(A, lam, dinv, qh, lb, ub, pi)
            worst = eq
            for i in range(n):
                a = abs(x[i] - pi[i])
                if a > worst:
                    worst = a
                a = lb[i] - x[i]
                if a > worst:
                    worst = a
                a = x[i] - ub[i]
                if a > worst:
                    worst = a
            if worst <= tol:
                status = OK
                break
            if not math.isfinite(worst):
                status = STATE_NOT_FINITE
                break
            if farkas_infeasible(A, b, lb, ub, dl, bmax):
                status = INFEASIBLE
                break
    iterations[0] = it
    code = finish(P, q, A, b, lb, ub, x, lam, dinv, qh, pi, y, z, out)
    if code != OK:
        return code
    return status
