"""The chapter's recurrent network (3.11a,b): its vector field, projection and state residuals.

With Ĵ = ``problem.A``, ẋ̂_r = ``problem.b`` and Ω = [lb, ub] the network is

    ε ω̇ = −ω + P_Ω(−Ĵᵀλ),          ε λ̇ = Ĵ ω − ẋ̂_r.                              (3.11a,b)

Generalised to the step problem ``min ½ xᵀPx + qᵀx  s.t.  Ax = b,  lb ≤ x ≤ ub`` with
P = diag(p), p > 0 (the chapter's case is P = 2I, q = 0; the relaxed variant of
:mod:`forceqp.control.problem` has P = diag(2I, 2ρI)). Write D = P/2 (so ½xᵀPx = xᵀDx, the chapter's
H(ω) = ωᵀω when D = I). The projection network is

    ε ẋ = −x + π(λ),     π(λ) = P_Ω(−D⁻¹(q/2 + Aᵀλ)),
    ε λ̇ = A x − b − ℓ λ                                                           (*)

with the leak ℓ = ``lambda_leak`` (0 by default: then (*) with P = 2I, q = 0 is literally
(3.11a,b)). Its fixed points are exactly the KKT points of the QP: x = P_Ω(−P⁻¹(q + Aᵀy))
with y = 2λ, and Ax = b — Theorem 3.1. (The linear term enters as q/2 because λ is the
chapter's multiplier of ``H = xᵀDx``, i.e. half the multiplier of the ½xᵀPx form.) The
projection onto a box is per coordinate and, P being diagonal, equals the P-weighted one.

**Duals.** The base convention ``P x + q + Aᵀ y + z_box = 0`` has y = 2λ; :func:`finish`
returns y = 2λ and the implied box multiplier z_box = −(P x + q + Aᵀ y). Both are exact only at
the fixed point (with a leak, at the leaky fixed point below).

**Leak.** With ℓ > 0 the fixed point is the KKT point of min xᵀDx + qᵀx + ‖Ax − b‖²/ℓ over the
box — the relaxed problem of :mod:`forceqp.control.problem` with ρ = 1/ℓ — so λ stays bounded when the
step is infeasible (b ∉ A(Ω)), where without it λ integrates a residual that never vanishes.
The clamp (``lambda_clamp`` c: λ clipped to [−c, c] after each sub-step, :func:`clamp_lambda`) is
the other remedy.

The functions here are numba kernels on preallocated arrays (no allocation); the state (x, λ)
and the outputs are updated in place. They assume the problem passed
:func:`forceqp.solvers.check.check_step_problem`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..check import residuals

#: Kernel outcomes. 0 is success and 1..5 are :func:`forceqp.solvers.check.value_defect`'s
#: codes (the problem's values break the contract); these follow them.
OK = 0
STATE_NOT_FINITE = 16
ITERATION_LIMIT = 17
INFEASIBLE = 18
PRECONDITIONER_FAILED = 19

#: Indices of the scalar results :func:`finish` writes into ``out``.
EQ_RESIDUAL, BOX_VIOLATION, STATIONARITY, LAMBDA_INF = 0, 1, 2, 3
N_OUT = 4


@njit(cache=True)
def prepare(P, q, dinv, qh):  # pragma: no cover - compiled
    """dinv = D⁻¹ = 2/diag(P) and qh = q/2, the two vectors π(λ) needs."""
    for i in range(P.shape[0]):
        dinv[i] = 2.0 / P[i, i]
        qh[i] = 0.5 * q[i]


@njit(cache=True)
def phi(z):  # pragma: no cover - compiled
    """φ(z) = (1 − e^{−z})/z, φ(0) = 1: the mean of e^{−s} over s ∈ [0, z]."""
    return -math.expm1(-z) / z if z > 0.0 else 1.0


@njit(cache=True)
def project(A, lam, dinv, qh, lb, ub, out):  # pragma: no cover - compiled
    """out = π(λ) = P_Ω(−D⁻¹(q/2 + Aᵀλ)), the projection term of (3.11a)."""
    n = out.shape[0]
    m = lam.shape[0]
    for i in range(n):
        s = qh[i]
        for k in range(m):
            s += A[k, i] * lam[k]
        v = -dinv[i] * s
        if v < lb[i]:
            v = lb[i]
        elif v > ub[i]:
            v = ub[i]
        out[i] = v


@njit(cache=True)
def lambda_rate(A, b, x, lam, leak, out):  # pragma: no cover - compiled
    """out = A x − b − ℓλ, the right-hand side of ε λ̇ in (3.11b) (with the leak ℓ)."""
    n = x.shape[0]
    for k in range(lam.shape[0]):
        s = -b[k] - leak * lam[k]
        for i in range(n):
            s += A[k, i] * x[i]
        out[k] = s


@njit(cache=True)
def vector_field(A, b, x, lam, leak, dinv, qh, lb, ub, fx, fl):  # pragma: no cover - compiled
    """(*) in the time τ = t/ε: fx = ε ẋ = π(λ) − x, fl = ε λ̇ = A x − b − ℓλ."""
    project(A, lam, dinv, qh, lb, ub, fx)
    for i in range(x.shape[0]):
        fx[i] -= x[i]
    lambda_rate(A, b, x, lam, leak, fl)


@njit(cache=True)
def box_hull(x, xold, lb, ub):  # pragma: no cover - compiled
    """Clip x to [min(x_old, lb), max(x_old, ub)].

    Every integrator's x-update (for euler and rk4 when h ≤ ε) is a convex combination of
    x_old and points of the box, so this only removes rounding: once in the box, x stays in it
    exactly; a state outside it (the box moved) is never pushed further out.
    """
    for i in range(x.shape[0]):
        lo = lb[i] if lb[i] < xold[i] else xold[i]
        hi = ub[i] if ub[i] > xold[i] else xold[i]
        if x[i] < lo:
            x[i] = lo
        elif x[i] > hi:
            x[i] = hi


@njit(cache=True)
def clamp_lambda(lam, c):  # pragma: no cover - compiled
    """λ ← clip(λ, −c, c) per entry; off when c is 0 or inf."""
    if c > 0.0 and c < np.inf:
        for k in range(lam.shape[0]):
            if lam[k] > c:
                lam[k] = c
            elif lam[k] < -c:
                lam[k] = -c


@njit(cache=True)
def clip_into_box(x, lb, ub):  # pragma: no cover - compiled
    """x ← clip(x, lb, ub) (``project_state``; the converged backend's warm start)."""
    for i in range(x.shape[0]):
        if x[i] < lb[i]:
            x[i] = lb[i]
        elif x[i] > ub[i]:
            x[i] = ub[i]


@njit(cache=True)
def finish(P, q, A, b, lb, ub, x, lam, dinv, qh, pi, y, z, out):  # pragma: no cover - compiled
    """The outputs of a state (x, λ): y = 2λ, z = −(P x + q + Aᵀy), and into ``out`` the
    equality residual ‖Ax − b‖∞, the box violation, the stationarity ‖x − π(λ)‖∞ and ‖λ‖∞.

    Returns :data:`STATE_NOT_FINITE` (nothing written) if x or λ is not finite, else :data:`OK`.
    """
    n = x.shape[0]
    m = lam.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return STATE_NOT_FINITE
    laminf = 0.0
    for k in range(m):
        if not math.isfinite(lam[k]):
            return STATE_NOT_FINITE
        a = abs(lam[k])
        if a > laminf:
            laminf = a
        y[k] = 2.0 * lam[k]
    eq, box = residuals(A, b, lb, ub, x)
    project(A, lam, dinv, qh, lb, ub, pi)
    stat = 0.0
    for i in range(n):
        a = abs(x[i] - pi[i])
        if a > stat:
            stat = a
        s = P[i, i] * x[i] + q[i]
        for k in range(m):
            s += A[k, i] * y[k]
        z[i] = -s
    out[EQ_RESIDUAL] = eq
    out[BOX_VIOLATION] = box
    out[STATIONARITY] = stat
    out[LAMBDA_INF] = laminf
    return OK
