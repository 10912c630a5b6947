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

**Dense P.** The projection network (**) of :mod:`~forceqp.solvers.rnn.network` the same way:
λ driven by the projected point, its gain G being this M = (A (2S) Aᵀ + δI)⁻¹ (for a diagonal
P, 2S = D⁻¹: the same M):

    x̃ = P_Ω(x − S(P x + q + 2Aᵀλ)),   x ← x̃ + (x − x̃) e^{−Δτ},   λ ← λ + Δτ M (A x̃ − b).

Its fixed point is the KKT point (network docstring: equilibria, Lyapunov argument); the
stopping test is max(‖Ax − b‖∞, box violation,
‖x − x̃(x, λ)‖∞) ≤ ``tol`` and the Farkas test uses d = −M(A x̃ − b). Convergence is linear with a
rate set by the conditioning of S^{1/2} P S^{1/2}: slower than for a diagonal P. For a diagonal
P, x − π(λ) is a distance to the minimiser of the Lagrangian; for a dense P, x − x̃ is a scaled
projected-gradient step, so the distance to the optimum can exceed ``tol`` by up to the
conditioning factor 1/λ_min(S^{1/2} P S^{1/2}) (the high profile's 1e-10 for agreement to 1e-8).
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
    cholesky_solve,
    clip_into_box,
    finish,
    finish_dense,
    is_diagonal,
    prepare,
    preconditioner,
    prepare_dense,
    project,
    project_dense,
)
from .workspace import (
    CHECK_EVERY,
    DENSE,
    DINV,
    DTAU,
    ITERATIONS,
    K_MAT,
    L_MAT,
    LAM,
    LSTAGE,
    MAX_SUB,
    PI,
    PRECOND,
    QH,
    RATE,
    RECORD,
    SCALE,
    TOL,
    VECTORS,
    XOLD,
    Y,
    Z,
    X,
)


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
def _start(x, lam, lb, ub):  # pragma: no cover - compiled
    """The warm start: a non-finite entry restarts from 0, x clipped into the box."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            x[i] = 0.0
    clip_into_box(x, lb, ub)
    for k in range(lam.shape[0]):
        if not math.isfinite(lam[k]):
            lam[k] = 0.0


@njit(cache=True)
def _max_abs(b):  # pragma: no cover - compiled
    bmax = 0.0
    for k in range(b.shape[0]):
        if abs(b[k]) > bmax:
            bmax = abs(b[k])
    return bmax


@njit(cache=True)
def _run_diagonal(P, q, A, b, lb, ub, x, lam, max_sub, dtau, precond, tol, check_every,
                  dinv, qh, pi, xold, dl, tmp, K, L, y, z, out):  # pragma: no cover - compiled
    """The loop of the module docstring for a diagonal P (network (*)); returns (code, it)."""
    prepare(P, q, dinv, qh)
    n = x.shape[0]
    m = lam.shape[0]
    _start(x, lam, lb, ub)
    if precond and m > 0:
        if not preconditioner(A, dinv, K, L):
            return PRECONDITIONER_FAILED, 0
    bmax = _max_abs(b)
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
    code = finish(P, q, A, b, lb, ub, x, lam, dinv, qh, pi, y, z, out)
    if code != OK:
        return code, it
    return status, it


@njit(cache=True)
def _run_dense(P, q, A, b, lb, ub, x, lam, max_sub, dtau, precond, tol, check_every,
               s, dinv, qh, xt, xold, dl, tmp, K, L, y, z, out):  # pragma: no cover - compiled
    """The loop for a dense P (network (**), module docstring); returns (code, it)."""
    prepare_dense(P, q, s, dinv, qh)
    n = x.shape[0]
    m = lam.shape[0]
    _start(x, lam, lb, ub)
    if precond and m > 0:
        if not preconditioner(A, dinv, K, L):
            return PRECONDITIONER_FAILED, 0
    bmax = _max_abs(b)
    e = math.exp(-dtau)
    status = ITERATION_LIMIT
    it = 0
    while it < max_sub:
        it += 1
        project_dense(P, q, A, x, lam, s, lb, ub, xt)
        for i in range(n):
            xold[i] = x[i]
            x[i] = xt[i] + (x[i] - xt[i]) * e
        box_hull(x, xold, lb, ub)
        for k in range(m):
            v = -b[k]
            for i in range(n):
                v += A[k, i] * xt[i]
            dl[k] = v
        if precond and m > 0:
            cholesky_solve(L, dl, tmp)
        for k in range(m):
            lam[k] += dtau * dl[k]
        if it % check_every == 0 or it == max_sub:
            project_dense(P, q, A, x, lam, s, lb, ub, xt)
            worst = 0.0
            for k in range(m):
                v = -b[k]
                for i in range(n):
                    v += A[k, i] * x[i]
                if abs(v) > worst:
                    worst = abs(v)
            for i in range(n):
                a = abs(x[i] - xt[i])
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
    code = finish_dense(P, q, A, b, lb, ub, x, lam, s, xt, y, z, out)
    if code != OK:
        return code, it
    return status, it


@njit(cache=True)
def converged(P, q, A, b, lb, ub, work):  # pragma: no cover - compiled
    """:func:`converge` without the value check (the problem already passed it)."""
    n = P.shape[0]
    m = A.shape[0]
    vec = work[VECTORS]
    rec = vec[RECORD]
    x, lam, y, z = vec[X, :n], vec[LAM, :m], vec[Y, :m], vec[Z, :n]
    dinv, qh, pi, xold = vec[DINV, :n], vec[QH, :n], vec[PI, :n], vec[XOLD, :n]
    dl, tmp = vec[RATE, :m], vec[LSTAGE, :m]
    K, L = work[K_MAT, :m, :m], work[L_MAT, :m, :m]
    max_sub = int(rec[MAX_SUB])
    dtau = rec[DTAU]
    precond = rec[PRECOND] != 0.0
    tol = rec[TOL]
    check_every = int(rec[CHECK_EVERY])
    if is_diagonal(P):
        rec[DENSE] = 0.0
        code, it = _run_diagonal(P, q, A, b, lb, ub, x, lam, max_sub, dtau, precond, tol,
                                 check_every, dinv, qh, pi, xold, dl, tmp, K, L, y, z, rec)
    else:
        rec[DENSE] = 1.0
        code, it = _run_dense(P, q, A, b, lb, ub, x, lam, max_sub, dtau, precond, tol,
                              check_every, vec[SCALE, :n], dinv, qh, pi, xold, dl, tmp, K, L,
                              y, z, rec)
    rec[ITERATIONS] = it
    return code


@njit(cache=True)
def converge(P, q, A, b, lb, ub, work):  # pragma: no cover - compiled
    """Run the (preconditioned) network in pseudo-time to its fixed point (module docstring);
    the state, settings and outputs in ``work`` (:mod:`~forceqp.solvers.rnn.workspace`).

    Returns the problem's value defect (1..5, state untouched), ``OK`` (converged),
    ``ITERATION_LIMIT``, ``INFEASIBLE``, ``STATE_NOT_FINITE`` or ``PRECONDITIONER_FAILED``;
    the record's ITERATIONS = sub-steps done.
    """
    code = value_defect(P, q, A, b, lb, ub)
    if code != OK:
        return code
    return converged(P, q, A, b, lb, ub, work)
