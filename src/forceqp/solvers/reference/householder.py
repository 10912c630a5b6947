"""Small dense least squares by Householder QR, in place over the workspace (no allocation).

Used by the least-squares stage (:mod:`.least_squares`): :func:`hqr` is a (column-pivoted)
Householder QR B Π = Q R, :func:`qmul` applies its Q, :func:`minnorm_lsq` the minimum-norm
least-squares solution A_F⁺ r through a complete orthogonal decomposition.
"""

from __future__ import annotations

import math

from numba import njit

from .workspace import (I_PERM, I_PERM2, QR_B, QR_B2, QR_C, QR_RDIAG, QR_RDIAG2, QR_VNORM,
                        QR_VNORM2, QR_W)


@njit(cache=True, error_model="numpy")
def hqr(B, m, nc, perm, rdiag, vn, c, applyc, tolrel, pivot):
    """Householder QR (column pivoting when ``pivot``) of the block B[:m, :nc], in place.

    B Π = Q R: R's strict upper triangle is left in B, its diagonal in ``rdiag``, the
    reflector of step j in B[j:m, j] with squared norm vn[j] (Q = H₀ ⋯ H_{k−1},
    H_j = I − 2 v vᵀ/vᵀv), Π in ``perm`` (column j of R is column perm[j] of B). With
    ``applyc``, c ← Qᵀ c. Stops at the numerical rank k (a pivot norm ≤ tolrel·|R₀₀|) and
    returns k.
    """
    for j in range(nc):
        perm[j] = j
    kmax = min(m, nc)
    big = 0.0
    for j in range(kmax):
        if pivot:
            best = -1.0
            jb = j
            for col in range(j, nc):
                acc = 0.0
                for i in range(j, m):
                    acc += B[i, col] * B[i, col]
                if acc > best:
                    best = acc
                    jb = col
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
        for col in range(j + 1, nc):
            dot = 0.0
            for i in range(j, m):
                dot += B[i, j] * B[i, col]
            f = 2.0 * dot / vv
            for i in range(j, m):
                B[i, col] -= f * B[i, j]
        if applyc:
            dot = 0.0
            for i in range(j, m):
                dot += B[i, j] * c[i]
            f = 2.0 * dot / vv
            for i in range(j, m):
                c[i] -= f * B[i, j]
        rdiag[j] = alpha
    return kmax


@njit(cache=True, error_model="numpy")
def qmul(B, m, k, vn, y):
    """y ← Q y for the Q of :func:`hqr` (k reflectors stored in B)."""
    for j in range(k - 1, -1, -1):
        dot = 0.0
        for i in range(j, m):
            dot += B[i, j] * y[i]
        f = 2.0 * dot / vn[j]
        for i in range(j, m):
            y[i] -= f * B[i, j]


@njit(cache=True, error_model="numpy")
def minnorm_lsq(A, idx, nf, r, p, vec, mat, iw):
    """p[:nf] ← A_F⁺ r, the minimum-norm least-squares solution on the columns idx[:nf].

    Pivoted QR A_F Π = Q [R₁₁ R₁₂; 0 0] (rank k by |R_jj| > 1e-12 |R₀₀|); full column rank:
    back substitution; otherwise the minimum-norm solution of [R₁₁ R₁₂] Πᵀp = (Qᵀr)₁
    through a QR of [R₁₁ R₁₂]ᵀ. Scratch: the QR_* rows and slabs, iw[I_PERM], iw[I_PERM2].
    Returns k.
    """
    m, n = A.shape
    B = mat[QR_B]
    B2 = mat[QR_B2]
    c = vec[QR_C]
    rd2 = vec[QR_RDIAG2]
    vn2 = vec[QR_VNORM2]
    rd = vec[QR_RDIAG]
    vn = vec[QR_VNORM]
    w = vec[QR_W]
    perm = iw[I_PERM]
    perm2 = iw[I_PERM2]
    for j in range(nf):
        col = idx[j]
        for k in range(m):
            B[k, j] = A[k, col]
    for k in range(m):
        c[k] = r[k]
    rank = hqr(B, m, nf, perm, rd, vn, c, True, 1e-12, True)
    if rank == nf:
        for j in range(rank - 1, -1, -1):
            acc = c[j]
            for col in range(j + 1, rank):
                acc -= B[j, col] * w[col]
            w[j] = acc / rd[j]
        for j in range(nf):
            p[perm[j]] = w[j]
        return rank
    # B2 = [R11 R12]ᵀ (nf × rank) = Q2 R2; solve R2ᵀ t = c[:rank], w = Q2 [t; 0]
    for i in range(rank):
        for col in range(nf):
            if col < i:
                B2[col, i] = 0.0
            elif col == i:
                B2[col, i] = rd[i]
            else:
                B2[col, i] = B[i, col]
    k2 = hqr(B2, nf, rank, perm2, rd2, vn2, c, False, 0.0, False)
    for col in range(nf):
        w[col] = 0.0
    for i in range(k2):
        acc = c[i]
        for j in range(i):
            acc -= B2[j, i] * w[j]
        w[i] = acc / rd2[i]
    qmul(B2, nf, k2, vn2, w)
    for j in range(nf):
        p[perm[j]] = w[j]
    return rank
