"""The chapter's recurrent network (3.11a,b): its vector field, projection and state residuals.

With Ĵ = ``problem.A``, ẋ̂_r = ``problem.b`` and Ω = [lb, ub] the network is

    ε ω̇ = −ω + P_Ω(−Ĵᵀλ),          ε λ̇ = Ĵ ω − ẋ̂_r.                              (3.11a,b)

It is generalised to the step problem ``min ½ xᵀPx + qᵀx  s.t.  Ax = b,  lb ≤ x ≤ ub`` with P
symmetric positive definite, in two forms: the chapter's own for a diagonal P, a projection
network for a dense P (e.g. an arm's mass matrix; Remark 3.2 leaves the objective to the
designer).

**Diagonal P** = diag(p), p > 0 (every off-diagonal entry exactly 0; the chapter's case is
P = 2I, q = 0; the relaxed variant of :mod:`forceqp.control.problem` has P = diag(2I, 2ρI)). Write
D = P/2 (so ½xᵀPx = xᵀDx, the chapter's H(ω) = ωᵀω when D = I). The network is

    ε ẋ = −x + π(λ),     π(λ) = P_Ω(−D⁻¹(q/2 + Aᵀλ)),
    ε λ̇ = A x − b − ℓ λ                                                           (*)

with the leak ℓ = ``lambda_leak`` (0 by default: then (*) with P = 2I, q = 0 is literally
(3.11a,b)). Its fixed points are exactly the KKT points of the QP: x = P_Ω(−P⁻¹(q + Aᵀy))
with y = 2λ, and Ax = b — Theorem 3.1. (The linear term enters as q/2 because λ is the
chapter's multiplier of ``H = xᵀDx``, i.e. half the multiplier of the ½xᵀPx form.) The
projection onto a box is per coordinate and, P being diagonal, equals the P-weighted one.

**Dense P.** π(λ) = argmin over Ω of the Lagrangian is then a box QP itself, so the network
relaxes x towards a projected gradient point instead (a projection neural network in the
family of Xia, Leung & Wang, IEEE TCAS-I 49(4), 2002, with the multiplier driven by the
projected point):

    ε ẋ = −x + x̃,        x̃(x, λ) = P_Ω(x − S (P x + q + 2Aᵀλ)),
    ε λ̇ = G (A x̃ − b − ℓ λ),   G = (A (2S) Aᵀ + δI)⁻¹                                (**)

with the diagonal metric S = diag(s), s_i = 1 / (ρ̄ P_ii), ρ̄ = max_i Σ_j |P_ij| / √(P_ii P_jj)
(Gershgorin's bound on the spectral radius of the Jacobi-scaled D_P^{-1/2} P D_P^{-1/2},
D_P = diag(P); so S^{1/2} P S^{1/2} ⪯ I), and δ = 1e-12·max(tr/m, 1) as in
:func:`preconditioner`. S is diagonal so that P_Ω stays a clip (a box projection in the
S⁻¹-metric is per coordinate). The gain G makes the network invariant to the scale of P and
of the rows of A (P → cP, q → cq, or A → RA, b → Rb, leave x(t) unchanged up to δ) and bounds
its stiffness (G A(2S)Aᵀ ⪯ I): with the chapter's gain 1 a joint of small inertia (small P_ii,
large s_i) would make λ's equation stiff beyond what h = ε/80 integrates. For a diagonal P,
ρ̄ = 1 and x̃ = π(λ).

*Equilibria.* x = x̃ means x = P_Ω(x − S g), g = P x + q + Aᵀy (y = 2λ), i.e. −g ∈ N_Ω(x)
(for a diagonal S the S⁻¹-projection's fixed-point condition is the normal-cone condition);
with ℓ = 0, A x̃ = b; so the equilibria are exactly the KKT points of the QP (with ℓ > 0,
those of the relaxed problem below).

*Convergence* (data frozen, as within a control period). Let (x*, λ*) be a KKT point,
δx = x − x*, δλ = λ − λ*, d = x̃ − x and

    V(x, λ) = ½ δxᵀ S⁻¹ δx + δλᵀ G⁻¹ δλ  (≥ 0, = 0 only at (x*, λ*)).

The S⁻¹-projection gives (x* − x̃)ᵀ(S⁻¹ d + g) ≥ 0 and the KKT condition gives
(x̃ − x*)ᵀ g* ≥ 0, g* = P x* + q + 2Aᵀλ*; adding them, (x̃ − x*)ᵀ S⁻¹ d ≤ −(x̃ − x*)ᵀ(P δx + 2Aᵀδλ).
With ε V̇ = δxᵀS⁻¹d + 2δλᵀ(A(x̃ − x*) − ℓδλ) (A x* − b = ℓλ*) and δx = x̃ − x* − d, the
multiplier terms cancel:

    ε V̇ ≤ −(δxᵀ P δx + dᵀ P δx + dᵀ S⁻¹ d) − 2ℓ ‖δλ‖²,

and the quadratic form in (δx, d) is positive definite because its Schur complement
S⁻¹ − P/4 is (S^{1/2} P S^{1/2} ⪯ I ≺ 4I). So V decreases strictly until δx = 0 and d = 0; by
LaSalle's principle every trajectory tends to the set of KKT points, and since V is a Lyapunov
function for each of them the limit is one KKT point. The argument holds for any constant
G ≻ 0 (G = I is the chapter's gain); the rate is set by the conditioning of S^{1/2} P S^{1/2}
(slow modes ~ ε ρ̄ / λ_min(D_P^{-1/2} P D_P^{-1/2})), so a dense P converges more slowly than
a diagonal one and an ill-conditioned one (an arm's mass matrix) more slowly still.

**Duals.** The base convention ``P x + q + Aᵀ y + z_box = 0`` has y = 2λ; :func:`finish`
returns y = 2λ and the implied box multiplier z_box = −(P x + q + Aᵀ y). Both are exact only at
the fixed point (with a leak, at the leaky fixed point below).

**Leak.** With ℓ > 0 the fixed point is the KKT point of min ½xᵀPx + qᵀx + ‖Ax − b‖²/ℓ over the
box — the relaxed problem of :mod:`forceqp.control.problem` with ρ = 1/ℓ — so λ stays bounded when the
step is infeasible (b ∉ A(Ω)), where without it λ integrates a residual that never vanishes
(in the dense case the argument above holds about the leaky fixed point, the leak adding
−2ℓ‖δλ‖²; the exponential schemes' leak factor φ(ℓr) is then consistent but not exact). The clamp (``lambda_clamp`` c: λ clipped to [−c, c] after each sub-step,
:func:`clamp_lambda`) is the other remedy.

The functions here are numba kernels on preallocated arrays (no allocation); the state (x, λ)
and the outputs are updated in place. They assume the problem passed
:func:`forceqp.solvers.check.check_step_problem` (P symmetric positive definite).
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


# --- the dense-P network (**) -------------------------------------------------------------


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
    """K = A D⁻¹ Aᵀ + δI and its Cholesky factor L, δ = 1e-12·max(tr K/m, 1) raised ×100 until
    K + δI has a factor (:mod:`~forceqp.solvers.rnn.converged`); False if none found."""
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
def is_diagonal(P):  # pragma: no cover - compiled
    """True when every off-diagonal entry of P is exactly 0 (the chapter's network (*) runs)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            if i != j and P[i, j] != 0.0:
                return False
    return True


@njit(cache=True)
def prepare_dense(P, q, s, dinv, qh):  # pragma: no cover - compiled
    """s = 1/(ρ̄ diag(P)) with ρ̄ = max_i Σ_j |P_ij|/√(P_ii P_jj) (the metric S of (**)),
    dinv = 2s (the weights of the converged backend's preconditioner A (2S) Aᵀ, which is
    A D⁻¹ Aᵀ for a diagonal P) and qh = q/2."""
    n = P.shape[0]
    rho = 1.0
    for i in range(n):
        r = 0.0
        for j in range(n):
            r += abs(P[i, j]) / math.sqrt(P[i, i] * P[j, j])
        if r > rho:
            rho = r
    for i in range(n):
        s[i] = 1.0 / (rho * P[i, i])
        dinv[i] = 2.0 * s[i]
        qh[i] = 0.5 * q[i]


@njit(cache=True)
def project_dense(P, q, A, x, lam, s, lb, ub, out):  # pragma: no cover - compiled
    """out = x̃(x, λ) = P_Ω(x − S(P x + q + 2Aᵀλ)), the point (**) relaxes x towards."""
    n = x.shape[0]
    m = lam.shape[0]
    for i in range(n):
        g = q[i]
        for j in range(n):
            g += P[i, j] * x[j]
        for k in range(m):
            g += 2.0 * A[k, i] * lam[k]
        v = x[i] - s[i] * g
        if v < lb[i]:
            v = lb[i]
        elif v > ub[i]:
            v = ub[i]
        out[i] = v


@njit(cache=True)
def dense_rate(A, b, xt, lam, leak, L, tmp, out):  # pragma: no cover - compiled
    """out = G (A x̃ − b − ℓλ), the right-hand side of ε λ̇ in (**), G = (L Lᵀ)⁻¹."""
    lambda_rate(A, b, xt, lam, leak, out)
    if lam.shape[0] > 0:
        cholesky_solve(L, out, tmp)


@njit(cache=True)
def vector_field_dense(P, q, A, b, x, lam, leak, s, lb, ub, L, tmp,
                       fx, fl):  # pragma: no cover - compiled
    """(**) in the time τ = t/ε: fx = ε ẋ = x̃ − x, fl = ε λ̇ = G(A x̃ − b − ℓλ)."""
    project_dense(P, q, A, x, lam, s, lb, ub, fx)
    dense_rate(A, b, fx, lam, leak, L, tmp, fl)
    for i in range(x.shape[0]):
        fx[i] -= x[i]


@njit(cache=True)
def finish_dense(P, q, A, b, lb, ub, x, lam, s, xt, y, z, out):  # pragma: no cover - compiled
    """:func:`finish` for (**): the stationarity is ‖x − x̃(x, λ)‖∞ (0 exactly at a KKT point)
    and z = −(P x + q + Aᵀy) with the full P."""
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
    project_dense(P, q, A, x, lam, s, lb, ub, xt)
    stat = 0.0
    for i in range(n):
        a = abs(x[i] - xt[i])
        if a > stat:
            stat = a
        g = q[i]
        for j in range(n):
            g += P[i, j] * x[j]
        for k in range(m):
            g += A[k, i] * y[k]
        z[i] = -g
    out[EQ_RESIDUAL] = eq
    out[BOX_VIOLATION] = box
    out[STATIONARITY] = stat
    out[LAMBDA_INF] = laminf
    return OK
