"""The reference backend's dense path: the step QP (3.10) with a dense symmetric positive
definite P,

    min ½ xᵀ P x + qᵀ x   s.t.   A x = b,   lb ≤ x ≤ ub,                         (3.10)

solved exactly by a dual active-set method (Goldfarb–Idnani) on the bounds, warm-started from
the previous step's active set, certified by the KKT certificate of the general objective, and
with the least-squares compromise of :mod:`.least_squares` (stage 1 is independent of P) and
a stage 2 for the general objective when the equality misses the box.

**Working set.** W is a set of bounds held active (x_i = lb_i or ub_i, and every i with
lb_i = ub_i); F the rest. For a working set the equality-constrained problem (EQP) is

    min ½ xᵀ P x + qᵀ x   s.t.   A x = b,  x_W = v_W,

solved by :func:`eqp` through the Cholesky factor P_FF = L Lᵀ and the Schur complement

    S = Bᵀ B,   B = L⁻¹ A_Fᵀ,   S λ = −(b − A_W v_W) − Bᵀ L⁻¹ g,   g = q_F + P_FW v_W,    (E1)
    x_F = −L⁻ᵀ (L⁻¹ g + B λ),   z_W = −(P x + q + Aᵀ λ)_W,   z_F = 0,                    (E2)

(S by a pivoted Cholesky factorisation, one step of iterative refinement on the EQP's KKT
system; a rank-deficient S with a consistent EQP takes the basic λ), so that
P x + q + Aᵀλ + z = 0 holds by construction (forceqp's convention, z_i > 0 at ub_i, z_i < 0 at lb_i).

**Dual active set** (:func:`dual_active_set`). Start from a dual-feasible working set (every
z_i of W with its bound's sign): the previous step's W with its wrong-signed bounds dropped,
or W = {i : lb_i = ub_i}. While some free x_p violates its bound, add p: along the segment
from the current point to the EQP of W ∪ {p at its bound} the point stays the EQP of
W ∪ {p at an intermediate value}, primal and dual quantities move affinely and z_p grows with
the sign of its bound (the optimal value of the EQP is convex in the value of x_p). When some
z_i of W would change sign first, the step stops there and i leaves W (partial step). When
p's bound is linearly dependent on A and W (the EQP with p fixed inconsistent, S singular;
a null vector w, A_Fᵀw = 0, with (Aᵀw)_p ≠ 0), only the multipliers move, λ ← λ − t σ w / (Aᵀw)_p; if no z_i of W blocks this ray,
the equality misses the box (Goldfarb–Idnani's infeasibility test). Each step keeps dual
feasibility and raises the dual objective, so working sets do not repeat (finite; an
iteration cap guards against ties under rounding).

**Step** (:func:`solve_dense_step`): the method warm, then cold; ``optimal`` only when the
certificate holds (:func:`kkt_residuals_dense`, the rule of :func:`.certificate.certified`).
Otherwise stage 1 (:func:`.least_squares.bvls`) decides feasibility, ‖A x₁ − b‖∞ > feas_tol
is ``infeasible`` with the stage-2 compromise (:func:`stage2_dense`), a feasible step whose
method failed is ``inaccurate`` unless its compromise passes the certificate of the problem.

Scratch is one float array ``dwork`` of :func:`make_dense_workspace` (row 0: named vectors;
slabs 1.. : named matrices); the backend keeps it as the last slabs of its one workspace array
(:func:`with_dense_slabs`), between steps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..check import residuals, value_defect
from .certificate import EPS64, certified
from .least_squares import STAGE2_TOL, bvls
from .step import solve_step
from .workspace import (CERT_TOL, CHECK_TOL, DEFECT, FALLBACK, FEAS_TOL, INFEASIBLE, INVALID,
                        ITERATIONS, KKT, LAM, MATRICES, MAX_ITER, N_INT, NOT_CONVERGED, PATTERN,
                        N_MAT, RECORD, SOLVED, STAGE1_RESIDUAL, STAGE1_X, VECTORS, WARM_START,
                        Workspace, X, Y, Z)

#: EQP results of :func:`eqp`: solved (S of any rank, the EQP consistent); inconsistent, S of
#: rank r < m (its m − r null vectors in the NULLS slab, r in dw[0, SCAL, 0])
EQP_OK = 0
EQP_SINGULAR = 1
#: the working set is degenerate beyond the method (rank of S < m − 1, or P_FF not positive)
DEGENERATE = 4

#: DEFECT code of a P that is not positive definite (its Cholesky factorisation fails)
NOT_PD = 100
NOT_PD_MESSAGE = "P must be symmetric positive definite"

#: pivot of the Cholesky factorisation of S below which S counts as singular (relative to its
#: largest diagonal entry)
S_PIVOT_TOL = 1e-13
#: ‖A_F x_F − c‖∞ (relative to 1 + its terms' magnitude) under which an EQP with a singular S
#: is consistent
CONSISTENT_TOL = 1e-11
#: bound violation (relative to 1 + |bound|) under which a free coordinate counts as inside
PRIMAL_TOL = 1e-13

# --- rows of dwork[0] ---------------------------------------------------------------------
FIX = 0        # working set (persists): 0 free, −1 at lb, +1 at ub, 2 fixed (lb = ub, pinned)
FIXV = 1       # the value of each fixed coordinate
XP = 2         # x of the target EQP
LP_ = 3        # λ of the target EQP
ZP = 4         # z of the target EQP
GV = 5         # g = q_F + P_FW v_W, then L⁻¹ g
CV = 6         # c = b − A_W v_W, then the right-hand side of (E1)
NULLW = 7      # the null vector w of S of the dual ray
T1 = 8         # scratch
T2 = 9         # scratch
IDX = 10       # free coordinates (as floats)
PERM = 11      # pivot order of S (as floats)
PARTS = 12     # the certificate's residuals
LB2 = 13       # stage 2: pinned box
UB2 = 14
PIN = 15       # stage 2: (Aᵀ r)_i of the pinned coordinates (0: not pinned)
B2 = 16        # stage 2: b₂ = A x₁
R2 = 17        # stage 2: r = b − A x₁
FIX2 = 18      # stage 2: its own working set
F1 = 19        # right-hand sides of the KKT solve
F2 = 20
XS = 21        # x_F of the KKT solve
DXS = 22       # its refinement
DLS = 23       # the refinement of λ
SCAL = 24      # scalars: [0] the rank of S at the last EQP
N_DVEC = 25

#: the first slab of the dense workspace inside the backend's one array (:func:`with_dense_slabs`)
DENSE_BASE = MATRICES + N_MAT

# --- slabs of dwork ------------------------------------------------------------------------
LCH = 1        # Cholesky factor of P_FF (lower)
BM = 2         # B = L⁻¹ A_Fᵀ (nf × m)
SM = 3         # S (full, symmetric)
LS = 4         # pivoted Cholesky factor of S (lower, in pivot order)
NULLS = 5      # null vectors of S (rows) of an inconsistent EQP
N_DSLAB = 6


def make_dense_workspace(m: int, n: int) -> np.ndarray:
    """A zeroed dense workspace for A of shape (m, n) (module docstring)."""
    side = max(n + m, N_DVEC, 2)
    return np.zeros((N_DSLAB, side, side))


@njit(cache=True)
def is_diagonal(P) -> bool:
    """True when every off-diagonal entry of P is 0 (a NaN off the diagonal is not 0)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            if i != j and P[i, j] != 0.0:
                return False
    return True


@njit(cache=True, error_model="numpy")
def cholesky_ok(P, Lm) -> bool:
    """Lm ← the Cholesky factor of P (lower); False when P is not (numerically) positive
    definite: a pivot ≤ 0, or not finite."""
    n = P.shape[0]
    for a in range(n):
        for c in range(a + 1):
            acc = P[a, c]
            for h in range(c):
                acc -= Lm[a, h] * Lm[c, h]
            if a == c:
                if not (acc > 0.0 and acc < np.inf):
                    return False
                Lm[a, a] = math.sqrt(acc)
            else:
                Lm[a, c] = acc / Lm[c, c]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _kkt_solve(L, B, G, perm, nf, m, rank, f1, f2, xs, ls, t1, t2):
    """[P_FF A_Fᵀ; A_F 0] [xs; ls] = [f1; f2] through L (P_FF = L Lᵀ), B = L⁻¹A_Fᵀ and the
    pivoted factor G of S = BᵀB of rank ``rank``: S ls = Bᵀ L⁻¹ f1 − f2 (rank < m: the basic
    solution, zero on the pivots past the rank), xs = L⁻ᵀ(L⁻¹ f1 − B ls)."""
    for a in range(nf):
        acc = f1[a]
        for h in range(a):
            acc -= L[a, h] * t1[h]
        t1[a] = acc / L[a, a]
    for k in range(m):
        acc = -f2[k]
        for a in range(nf):
            acc += B[a, k] * t1[a]
        t2[k] = acc
    # ls = S⁻¹ t2 (Π S Πᵀ = G Gᵀ), in pivot order, then back to the natural order
    for j in range(rank, m):
        ls[j] = 0.0
    for j in range(rank):
        acc = t2[int(perm[j])]
        for h in range(j):
            acc -= G[j, h] * ls[h]
        ls[j] = acc / G[j, j]
    for j in range(rank - 1, -1, -1):
        acc = ls[j]
        for h in range(j + 1, rank):
            acc -= G[h, j] * ls[h]
        ls[j] = acc / G[j, j]
    for j in range(m):
        t2[int(perm[j])] = ls[j]
    for k in range(m):
        ls[k] = t2[k]
    for a in range(nf):
        acc = t1[a]
        for k in range(m):
            acc -= B[a, k] * ls[k]
        t1[a] = acc
    for a in range(nf - 1, -1, -1):
        acc = t1[a]
        for h in range(a + 1, nf):
            acc -= L[h, a] * xs[h]
        xs[a] = acc / L[a, a]


@njit(cache=True, error_model="numpy")
def eqp(P, q, A, b, fix, fixv, x, lam, z, dw):
    """The EQP of the working set ``fix`` (values ``fixv``) by (E1), (E2) with one step of iterative
    refinement on the KKT system of the EQP: x, λ, z out.

    Returns EQP_OK (S of rank r ≤ m: for r < m when A_F x_F = c holds to
    :data:`CONSISTENT_TOL`, λ then the basic multiplier); EQP_SINGULAR when S has rank r < m
    and the EQP is inconsistent (its m − r null vectors w, ‖w‖∞ = 1, in the rows of
    dw[NULLS], r in dw[0, SCAL, 0]; x, λ, z untouched); DEGENERATE when P_FF is not positive
    definite.
    """
    m, n = A.shape
    V = dw[0]
    L = dw[LCH]
    B = dw[BM]
    S = dw[SM]
    G = dw[LS]
    idx = V[IDX]
    g = V[GV]
    c = V[CV]
    perm = V[PERM]
    nf = 0
    for i in range(n):
        if fix[i] == 0.0:
            idx[nf] = i
            nf += 1
    # L Lᵀ = P_FF
    for a in range(nf):
        ia = int(idx[a])
        for cc in range(a + 1):
            acc = P[ia, int(idx[cc])]
            for h in range(cc):
                acc -= L[a, h] * L[cc, h]
            if a == cc:
                if not acc > 0.0:
                    return DEGENERATE
                L[a, a] = math.sqrt(acc)
            else:
                L[a, cc] = acc / L[cc, cc]
    # g = q_F + P_FW v_W ;  c = b − A_W v_W
    for a in range(nf):
        ia = int(idx[a])
        acc = q[ia]
        for j in range(n):
            if fix[j] != 0.0:
                acc += P[ia, j] * fixv[j]
        g[a] = acc
    for k in range(m):
        acc = b[k]
        for j in range(n):
            if fix[j] != 0.0:
                acc -= A[k, j] * fixv[j]
        c[k] = acc
    # B = L⁻¹ A_Fᵀ, S = Bᵀ B
    for k in range(m):
        for a in range(nf):
            acc = A[k, int(idx[a])]
            for h in range(a):
                acc -= L[a, h] * B[h, k]
            B[a, k] = acc / L[a, a]
    maxd = 0.0
    for k in range(m):
        for j in range(k + 1):
            acc = 0.0
            for a in range(nf):
                acc += B[a, k] * B[a, j]
            S[k, j] = acc
            S[j, k] = acc
        maxd = max(maxd, S[k, k])
    # pivoted Cholesky Π S Πᵀ = G Gᵀ (full symmetric trailing updates; m is small)
    for k in range(m):
        perm[k] = k
        for j in range(m):
            G[k, j] = S[k, j]
    rank = m
    for j in range(m):
        piv = j
        for i in range(j + 1, m):
            if G[i, i] > G[piv, piv]:
                piv = i
        if piv != j:
            for h in range(m):
                t = G[j, h]
                G[j, h] = G[piv, h]
                G[piv, h] = t
            for h in range(m):
                t = G[h, j]
                G[h, j] = G[h, piv]
                G[h, piv] = t
            t = perm[j]
            perm[j] = perm[piv]
            perm[piv] = t
        dj = G[j, j]
        if not dj > S_PIVOT_TOL * maxd:
            rank = j
            break
        s = math.sqrt(dj)
        G[j, j] = s
        for i in range(j + 1, m):
            G[i, j] /= s
        for i in range(j + 1, m):
            for h in range(j + 1, m):
                G[i, h] -= G[i, j] * G[h, j]
    # [P_FF A_Fᵀ; A_F 0] [x_F; λ] = [−g; c], then one step of iterative refinement
    f1 = V[F1]
    f2 = V[F2]
    xs = V[XS]
    for a in range(nf):
        f1[a] = -g[a]
    for k in range(m):
        f2[k] = c[k]
    _kkt_solve(L, B, G, perm, nf, m, rank, f1, f2, xs, lam, V[T1], V[T2])
    for a in range(nf):
        ia = int(idx[a])
        acc = -g[a]
        for bb in range(nf):
            acc -= P[ia, int(idx[bb])] * xs[bb]
        for k in range(m):
            acc -= A[k, ia] * lam[k]
        f1[a] = acc
    for k in range(m):
        acc = c[k]
        for a in range(nf):
            acc -= A[k, int(idx[a])] * xs[a]
        f2[k] = acc
    t1 = V[T1]
    t2 = V[T2]
    dx = V[DXS]
    dl = V[DLS]
    _kkt_solve(L, B, G, perm, nf, m, rank, f1, f2, dx, dl, t1, t2)
    for a in range(nf):
        t1[a] = xs[a] + dx[a]
    for k in range(m):
        lam[k] += dl[k]
    V[SCAL, 0] = rank
    if rank < m:
        # rank-deficient S: the EQP is consistent (x_F unique, λ the basic multiplier) when
        # A_F x_F = c holds to rounding; otherwise its null vectors (pivot order
        # [−G₁₁⁻ᵀ G₂₁ᵀ e_j; e_j], ‖·‖∞ = 1) into the NULLS slab
        res = 0.0
        scale = 0.0
        for k in range(m):
            acc = c[k]
            mag = abs(c[k])
            for a in range(nf):
                t = A[k, int(idx[a])] * t1[a]
                acc -= t
                mag += abs(t)
            res = max(res, abs(acc))
            scale = max(scale, mag)
        if res > CONSISTENT_TOL * (1.0 + scale):
            NS = dw[NULLS]
            t2 = V[T2]
            for jn in range(m - rank):
                for j in range(m):
                    t2[j] = 0.0
                t2[rank + jn] = 1.0
                for j in range(rank - 1, -1, -1):
                    acc = -G[rank + jn, j]
                    for h in range(j + 1, rank):
                        acc -= G[h, j] * t2[h]
                    t2[j] = acc / G[j, j]
                big = 0.0
                for j in range(m):
                    big = max(big, abs(t2[j]))
                for j in range(m):
                    NS[jn, int(perm[j])] = t2[j] / big
            return EQP_SINGULAR
    for i in range(n):
        if fix[i] != 0.0:
            x[i] = fixv[i]
    for a in range(nf):
        x[int(idx[a])] = t1[a]
    for i in range(n):
        if fix[i] == 0.0:
            z[i] = 0.0
            continue
        acc = q[i]
        for j in range(n):
            acc += P[i, j] * x[j]
        for k in range(m):
            acc += A[k, i] * lam[k]
        z[i] = -acc
    return EQP_OK


@njit(cache=True)
def cold_set(lb, ub, fix, fixv):
    """The cold working set: only the coordinates with lb_i = ub_i (fixed there)."""
    for i in range(lb.shape[0]):
        if lb[i] == ub[i]:
            fix[i] = 2.0
            fixv[i] = lb[i]
        else:
            fix[i] = 0.0


@njit(cache=True)
def _sanitize(lb, ub, fix, fixv):
    """The warm working set made valid for this box: lb_i = ub_i fixed, a bound that is
    infinite now freed, values at this box's bounds."""
    for i in range(lb.shape[0]):
        if lb[i] == ub[i]:
            fix[i] = 2.0
            fixv[i] = lb[i]
        elif fix[i] == -1.0 and lb[i] > -np.inf:
            fixv[i] = lb[i]
        elif fix[i] == 1.0 and ub[i] < np.inf:
            fixv[i] = ub[i]
        else:
            fix[i] = 0.0


@njit(cache=True, error_model="numpy")
def dual_active_set(P, q, A, b, lb, ub, x, lam, z, fix, maxit, dw):
    """The dual active-set method (module docstring) from the working set ``fix`` (sanitized
    for this box; cold when it is singular); x, λ, z and ``fix`` out.

    Returns (code, iterations): SOLVED (no bound violated beyond PRIMAL_TOL), INFEASIBLE (an
    unblocked dual ray), NOT_CONVERGED (iteration cap) or DEGENERATE.
    """
    m, n = A.shape
    V = dw[0]
    fixv = V[FIXV]
    xp = V[XP]
    lp = V[LP_]
    zp = V[ZP]
    w = V[NULLW]
    _sanitize(lb, ub, fix, fixv)
    it = 0
    code = eqp(P, q, A, b, fix, fixv, x, lam, z, dw)
    if code != EQP_OK:
        cold_set(lb, ub, fix, fixv)
        code = eqp(P, q, A, b, fix, fixv, x, lam, z, dw)
        if code != EQP_OK:
            return DEGENERATE, it
    # dual feasibility of the (warm) working set: drop wrong-signed bounds one at a time
    while True:
        worst = 0.0
        jw = -1
        for i in range(n):
            f = fix[i]
            if f == 1.0 or f == -1.0:
                v = -f * z[i]
                if v > worst:
                    worst = v
                    jw = i
        if jw < 0:
            break
        it += 1
        fix[jw] = 0.0
        code = eqp(P, q, A, b, fix, fixv, x, lam, z, dw)
        if code != EQP_OK:
            cold_set(lb, ub, fix, fixv)
            code = eqp(P, q, A, b, fix, fixv, x, lam, z, dw)
            if code != EQP_OK:
                return DEGENERATE, it
    while True:
        # the most violated free bound
        p = -1
        worst = 0.0
        for i in range(n):
            if fix[i] != 0.0:
                continue
            vl = lb[i] - x[i]
            vu = x[i] - ub[i]
            if vl > PRIMAL_TOL * (1.0 + abs(lb[i])) and vl > worst:
                worst = vl
                p = i
            elif vu > PRIMAL_TOL * (1.0 + abs(ub[i])) and vu > worst:
                worst = vu
                p = i
        if p < 0:
            return SOLVED, it
        sig = 1.0 if x[p] > ub[p] else -1.0
        fix[p] = sig
        fixv[p] = ub[p] if sig > 0.0 else lb[p]
        z[p] = 0.0
        added = False
        for inner in range(n + 1):
            if it >= maxit:
                return NOT_CONVERGED, it
            it += 1
            code = eqp(P, q, A, b, fix, fixv, xp, lp, zp, dw)
            if code == EQP_OK:
                tmin = 1.0
                jd = -1
                for i in range(n):
                    f = fix[i]
                    if i == p or not (f == 1.0 or f == -1.0):
                        continue
                    if f * zp[i] < 0.0:
                        t = (f * z[i]) / (f * z[i] - f * zp[i])
                        if t < tmin:
                            tmin = t
                            jd = i
                if jd < 0:
                    for i in range(n):
                        x[i] = xp[i]
                        z[i] = zp[i]
                    for k in range(m):
                        lam[k] = lp[k]
                    added = True
                    break
                for i in range(n):
                    x[i] += tmin * (xp[i] - x[i])
                    z[i] += tmin * (zp[i] - z[i])
                for k in range(m):
                    lam[k] += tmin * (lp[k] - lam[k])
                fix[jd] = 0.0
                z[jd] = 0.0
            elif code == EQP_SINGULAR:
                # dual ray: dλ = −σ w / (Aᵀw)_p, dz_i = σ (Aᵀw)_i / (Aᵀw)_p on W, x fixed;
                # w the null vector of S with the largest |(Aᵀw)_p|
                NS = dw[NULLS]
                ap = 0.0
                for jn in range(m - int(V[SCAL, 0])):
                    acc = 0.0
                    for k in range(m):
                        acc += A[k, p] * NS[jn, k]
                    if abs(acc) > abs(ap):
                        ap = acc
                        for k in range(m):
                            w[k] = NS[jn, k]
                if ap == 0.0:
                    return DEGENERATE, it
                tmin = np.inf
                jd = -1
                for i in range(n):
                    f = fix[i]
                    if i == p or not (f == 1.0 or f == -1.0):
                        continue
                    ai = 0.0
                    for k in range(m):
                        ai += A[k, i] * w[k]
                    dzi = sig * ai / ap
                    if f * dzi < 0.0:
                        t = (f * z[i]) / (-f * dzi)
                        if t < tmin:
                            tmin = t
                            jd = i
                if jd < 0:
                    return INFEASIBLE, it
                for k in range(m):
                    lam[k] -= tmin * sig * w[k] / ap
                for i in range(n):
                    f = fix[i]
                    if f == 0.0 or f == 2.0 or i == p:
                        continue
                    ai = 0.0
                    for k in range(m):
                        ai += A[k, i] * w[k]
                    z[i] += tmin * sig * ai / ap
                z[p] += tmin * sig
                fix[jd] = 0.0
                z[jd] = 0.0
            else:
                return DEGENERATE, it
        if not added:
            return NOT_CONVERGED, it


@njit(cache=True, error_model="numpy")
def kkt_residuals_dense(P, q, A, b, lb, ub, x, y, z, parts):
    """parts[:5] ← the residuals of :data:`.certificate.PARTS` at (x, y, z) for a dense P
    (stationarity ‖P x + q + Aᵀy + z‖∞, ‖A x − b‖∞, box, complementarity, dual sign); returns
    (max, dual floor, primal floor) with the floors of :mod:`.certificate`, the dual one over
    Σ_j |P_ij x_j| + |q_i| + Σ_k |A_ki y_k|."""
    m, n = A.shape
    stat = 0.0
    box = 0.0
    comp = 0.0
    sign = 0.0
    dscale = 0.0
    for i in range(n):
        xi = x[i]
        acc = q[i] + z[i]
        mag = abs(q[i])
        for j in range(n):
            t = P[i, j] * x[j]
            acc += t
            mag += abs(t)
        for k in range(m):
            t = A[k, i] * y[k]
            acc += t
            mag += abs(t)
        dscale = max(dscale, mag)
        stat = max(stat, abs(acc))
        box = max(box, lb[i] - xi, xi - ub[i])
        zi = z[i]
        if zi > 0.0:
            if ub[i] == np.inf:
                sign = max(sign, zi)
                comp = max(comp, zi)
            else:
                comp = max(comp, zi * min(1.0, abs(ub[i] - xi)))
        elif zi < 0.0:
            if lb[i] == -np.inf:
                sign = max(sign, -zi)
                comp = max(comp, -zi)
            else:
                comp = max(comp, -zi * min(1.0, abs(xi - lb[i])))
    eq = 0.0
    pscale = 0.0
    for k in range(m):
        acc = -b[k]
        mag = abs(b[k])
        for i in range(n):
            t = A[k, i] * x[i]
            acc += t
            mag += abs(t)
        eq = max(eq, abs(acc))
        pscale = max(pscale, mag)
    parts[0] = stat
    parts[1] = eq
    parts[2] = box
    parts[3] = comp
    parts[4] = sign
    worst = max(stat, eq, box, comp, sign)
    return worst, EPS64 * dscale, EPS64 * pscale


@njit(cache=True, error_model="numpy")
def stage2_dense(P, q, A, b, lb, ub, x1, x, lam, z, maxit, dw):
    """Stage 2 of the compromise for a dense P: min ½xᵀPx + qᵀx s.t. A x = b₂ = A x₁, box.

    First with the coordinates pinned that sit at their bound in every stage-1 minimiser
    (stage-1 gradient −(Aᵀr)_i clearly signed, |(Aᵀr)_i| ≥ 1e-6 ‖A_i‖ ‖r‖, r = b − A x₁), by
    :func:`dual_active_set`, then the dual ray of stage 2, λ ← λ − t r with the smallest t ≥ 0
    that gives the pinned coordinates their bound's sign, z = −(P x + q + Aᵀλ) on the
    coordinates at a bound; accepted when its certificate at b₂ is within STAGE2_TOL + its
    dual floor and the floor ≤ STAGE2_TOL (moderate multipliers). Otherwise the method on the
    unpinned box at b₂ (SOLVED when it stops at a point that satisfies its own test); last
    x = x₁, λ = 0, z = 0. Returns (code, iterations).
    """
    m, n = A.shape
    V = dw[0]
    b2 = V[B2]
    r = V[R2]
    lb2 = V[LB2]
    ub2 = V[UB2]
    pin = V[PIN]
    fix2 = V[FIX2]
    rn = 0.0
    for k in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[k, i] * x1[i]
        b2[k] = acc
        r[k] = b[k] - acc
        rn += r[k] * r[k]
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
    cold_set(lb2, ub2, fix2, V[FIXV])
    code, it = dual_active_set(P, q, A, b2, lb2, ub2, x, lam, z, fix2, maxit, dw)
    if code == SOLVED:
        t = 0.0
        for i in range(n):
            ai = pin[i]
            if ai < 0.0 and z[i] > 0.0:
                t = max(t, z[i] / -ai)
            elif ai > 0.0 and z[i] < 0.0:
                t = max(t, -z[i] / ai)
        for k in range(m):
            lam[k] -= t * r[k]
        for i in range(n):
            if lb[i] < x[i] < ub[i]:
                z[i] = 0.0
                continue
            acc = q[i]
            for j in range(n):
                acc += P[i, j] * x[j]
            for k in range(m):
                acc += A[k, i] * lam[k]
            z[i] = -acc
        worst, dual_floor, _ = kkt_residuals_dense(P, q, A, b2, lb, ub, x, lam, z, V[PARTS])
        if worst <= STAGE2_TOL + dual_floor and dual_floor <= STAGE2_TOL:
            return SOLVED, it
    cold_set(lb, ub, fix2, V[FIXV])
    code, it2 = dual_active_set(P, q, A, b2, lb, ub, x, lam, z, fix2, maxit, dw)
    it += it2
    if code == SOLVED:
        return SOLVED, it
    for i in range(n):
        x[i] = x1[i]
        z[i] = 0.0
    for k in range(m):
        lam[k] = 0.0
    return NOT_CONVERGED, it


@njit(cache=True, error_model="numpy", inline="always")
def _certify(P, q, A, b, lb, ub, x, y, z, r, dw, bn):
    """The certificate of (3.10) at (x, y, z) into dw[0, PARTS] and r[KKT]; True if it holds
    (:func:`.certificate.certified`)."""
    parts = dw[0, PARTS]
    worst, dual_floor, primal_floor = kkt_residuals_dense(P, q, A, b, lb, ub, x, y, z, parts)
    r[KKT] = worst
    return certified(parts, dual_floor, primal_floor, r[CERT_TOL], bn, r[CHECK_TOL])


@njit(cache=True, error_model="numpy")
def solve_dense_step(P, q, A, b, lb, ub, work, dw):
    """One step of the dense path (module docstring) on the workspaces ``work``
    (:mod:`forceqp.solvers.reference.workspace`, its record row, answer rows and stage-1 scratch) and ``dw``. Returns
    SOLVED, INFEASIBLE, NOT_CONVERGED or INVALID (record DEFECT: the code of
    :func:`forceqp.solvers.check.value_defect`, or :data:`NOT_PD`)."""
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
    defect = value_defect(P, q, A, b, lb, ub)
    if defect == 0:
        for i in range(n):
            for j in range(i):
                if P[i, j] != P[j, i]:
                    defect = 1
        if defect == 0 and not cholesky_ok(P, dw[LCH]):
            defect = NOT_PD
    r[DEFECT] = defect
    V = dw[0]
    fix = V[FIX]
    if defect != 0:
        for i in range(n):
            x[i] = 0.0
            z[i] = 0.0
            fix[i] = 0.0
        for k in range(m):
            y[k] = 0.0
        return INVALID
    maxit = int(r[MAX_ITER]) + 4 * n
    warm = r[WARM_START] != 0.0
    bn = 0.0
    for k in range(m):
        bn = max(bn, abs(b[k]))
    if not warm:
        cold_set(lb, ub, fix, V[FIXV])
    code, it = dual_active_set(P, q, A, b, lb, ub, x, y, z, fix, maxit, dw)
    if code == SOLVED and _certify(P, q, A, b, lb, ub, x, y, z, r, dw, bn):
        r[ITERATIONS] = it
        return SOLVED
    if warm:
        cold_set(lb, ub, fix, V[FIXV])
        code, it2 = dual_active_set(P, q, A, b, lb, ub, x, y, z, fix, maxit, dw)
        it += it2
        if code == SOLVED and _certify(P, q, A, b, lb, ub, x, y, z, r, dw, bn):
            r[ITERATIONS] = it
            return SOLVED
    # the least-squares compromise: stage 1 decides feasibility
    x1 = vec[STAGE1_X]
    iw = np.empty((N_INT, n), dtype=np.int64)
    it1 = bvls(A, b, lb, ub, x1, 20 * n + 50, vec[PATTERN], False, vec, mat, iw)
    it += max(it1, 0)
    r1 = residuals(A, b, lb, ub, x1)[0]
    code2, it2 = stage2_dense(P, q, A, b, lb, ub, x1, x, y, z, maxit, dw)
    it += it2
    status = NOT_CONVERGED
    if r1 > r[FEAS_TOL] and it1 >= 0:
        status = INFEASIBLE
        r[KKT] = kkt_residuals_dense(P, q, A, b, lb, ub, x, y, z, V[PARTS])[0]
    elif _certify(P, q, A, b, lb, ub, x, y, z, r, dw, bn):
        status = SOLVED
    cold_set(lb, ub, fix, V[FIXV])
    r[ITERATIONS] = it
    r[STAGE1_RESIDUAL] = r1
    r[FALLBACK] = 1.0
    for k in range(m):
        if not abs(y[k]) < np.inf:
            for j in range(m):
                y[j] = 0.0
            break
    return status


def with_dense_slabs(ws: Workspace, m: int, n: int) -> Workspace:
    """The workspace ``ws`` of :mod:`forceqp.solvers.reference.workspace` grown by the dense slabs: ONE array whose
    slabs from :data:`DENSE_BASE` on are the dense workspace (:func:`make_dense_workspace`),
    so that :func:`solve_any` takes the diagonal kernel's seven arguments."""
    side = max(n + m, N_DVEC, 2)
    k, rows, width = ws.work.shape
    work = np.zeros((DENSE_BASE + N_DSLAB, max(rows, side), max(width, side)))
    work[:k, :rows, :width] = ws.work
    return Workspace(work, work[VECTORS], work[MATRICES:])


@njit(cache=True, error_model="numpy")
def solve_any(P, q, A, b, lb, ub, work):
    """The dispatch of the reference backend: the diagonal kernel
    (:func:`.step.solve_step`, unchanged) when P is diagonal, else :func:`solve_dense_step`
    on the dense slabs of ``work`` (:func:`with_dense_slabs`)."""
    if is_diagonal(P):
        return solve_step(P, q, A, b, lb, ub, work)
    return solve_dense_step(P, q, A, b, lb, ub, work, work[DENSE_BASE:])


@njit(cache=True, error_model="numpy")
def compromise_dense(P, q, A, b, lb, ub, maxit, work, dw):
    """The compromise for a dense P (stage 1 cold, then :func:`stage2_dense`) into vec[X],
    vec[LAM], vec[Z] of ``work``: the twin of :func:`.least_squares.compromise`.

    Returns (code, iterations, ‖A x₁ − b‖∞, stage-1 success, stage-2 KKT max at b₂ = A x).
    """
    m, n = A.shape
    vec = work[VECTORS]
    mat = work[MATRICES:]
    x1 = vec[STAGE1_X]
    x = vec[X]
    lam = vec[LAM]
    z = vec[Z]
    iw = np.empty((N_INT, n), dtype=np.int64)
    it1 = bvls(A, b, lb, ub, x1, 20 * n + 50, vec[PATTERN], False, vec, mat, iw)
    code, it2 = stage2_dense(P, q, A, b, lb, ub, x1, x, lam, z, maxit, dw)
    r1 = residuals(A, b, lb, ub, x1)[0]
    bmax = 0.0
    for k in range(m):
        bmax = max(bmax, abs(b[k]))
    ok1 = it1 >= 0 or r1 <= 1e-13 * (1.0 + bmax)
    b2 = dw[0, B2]
    for k in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[k, i] * x[i]
        b2[k] = acc
    kkt = kkt_residuals_dense(P, q, A, b2, lb, ub, x, lam, z, dw[0, PARTS])[0]
    return code, max(it1, 0) + it2, r1, ok1, kkt
