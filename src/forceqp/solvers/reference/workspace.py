"""The reference backend's workspace: named preallocated arrays, and the kernels' one code set.

A :class:`Workspace` is made once per problem shape (m equality rows, n variables) and kept
by the backend between control steps, so that a step allocates nothing. It is ONE float
array ``work`` of slabs (one array: the compiled step is called with one workspace argument,
and every argument costs numba's dispatcher a typing and an unboxing per call):

- ``vec = work[VECTORS]``: float rows, one per named quantity (the row constants below;
  ``vec[LAM, :m]`` is the warm-start multiplier λ, ``vec[PATTERN, :n]`` the stage-1 working
  set, the others are scratch of one kernel each), at least max(m, 2n, 5) long;
- ``vec[RECORD]``: the row of named scalars (the column constants below): the settings in,
  the report of the last step out, and the flag that the previous step was infeasible
  (integers and flags stored exactly as floats: 0.0 false, 1.0 true);
- ``mat = work[MATRICES:]``: float square slabs of at least max(m, n), one per named matrix
  (``mat[NEWTON_M]`` is the Newton matrix (D2), ...).

Kernels index these by the names below, never by computed offsets.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# --- the one code set of the compiled kernels (mapped to Status at the Python boundary) -----
#: a stage reached its stopping test / the step is certified optimal
SOLVED = 0
#: the equality misses the box (dual ray found / stage-1 residual above feas_tol)
INFEASIBLE = 1
#: no convergence within the iteration limit, or no certificate
NOT_CONVERGED = 2
#: the problem breaks the check of :mod:`forceqp.solvers.check` (see ``rec["defect"]``)
INVALID = 3

# --- rows of Workspace.vec ----------------------------------------------------------------
LAM = 0            # λ: the multiplier of the last step, the next warm start (persists)
PATTERN = 1        # stage-1 working set: −1 at lb, +1 at ub, 0 free (persists)
DIAG = 2           # d = diag(P)
PRIMAL_U = 3       # u(λ) = −P⁻¹(q + Aᵀλ)            (D1)
X = 4              # x of the answer
Y = 5              # y of the answer (λ at the answer)
Z = 6              # z_box of the answer
STAGE1_X = 7       # x₁ of stage 1
STAGE2_B = 8       # b₂ = A x₁
NEWTON_F = 9       # residual F = A x(λ) − b [− (λ − λc)/σ]
NEWTON_S = 10      # Newton step s
NEWTON_R = 11      # solve / refinement vector
NEWTON_BEST = 12   # best λ at the rounding floor
NEWTON_W = 13      # w = Aᵀ s
NEWTON_V = 14      # v = P⁻¹ w
NEWTON_BREAKS = 15 # breakpoints of the line search (2n)
PROX_CENTER = 16   # λc of the proximal-point method
BV_R = 17          # stage-1 residual r = b − A x
BV_ANORM = 18      # column norms ‖A_i‖
BV_P = 19          # stage-1 free-set step
QR_C = 20          # Qᵀ r
QR_RDIAG2 = 21     # diag of the second QR (complete orthogonal decomposition)
QR_VNORM2 = 22     # reflector norms of the second QR
QR_RDIAG = 23      # diag of the first QR
QR_VNORM = 24      # reflector norms of the first QR
QR_W = 25          # solution in pivoted order
S2_R = 26          # stage 2: r = b − A x₁
S2_B2 = 27         # stage 2: A x during the checks
S2_V = 28          # stage 2: multiplier in pivoted order
S2_RDIAG = 29      # stage 2: QR diag
S2_VNORM = 30      # stage 2: QR reflector norms
S2_C = 31          # stage 2: c = P^{1/2} x₁ + P^{-1/2} q on the free set
S2_CC = 32         # stage 2: its projection
S2_SQRT_D = 33     # stage 2: √d on the free set
PIN_LB = 34        # stage 2 reduced: pinned lower bounds
PIN_UB = 35        # stage 2 reduced: pinned upper bounds
PIN_G = 36         # stage 2 reduced: A_iᵀ r of the pinned coordinates (0: not pinned)
KKT_PARTS = 37     # the certificate's residuals (certificate.PARTS)
RECORD = 38        # the named scalars (columns below)
N_VEC = 39

# --- columns of the record row vec[RECORD] --------------------------------------------------
MAX_ITER = 0          # setting: Newton iteration limit (per stage)
TOL = 1               # setting: relative Newton stop on ‖A x − b‖∞
CERT_TOL = 2          # setting: absolute KKT tolerance of `optimal`
FEAS_TOL = 3          # setting: stage-1 residual above which the step is infeasible
CHECK_TOL = 4         # setting: the profile's CHECK_TOL, cap on ‖A x − b‖∞ of `optimal`
WARM_START = 5        # setting: 1.0 to start from the previous step's λ
AFTER_INFEASIBLE = 6  # state: 1.0 when the previous step was infeasible
ITERATIONS = 7        # report: iterations of all stages
STAGE1_RESIDUAL = 8   # report: ‖A x₁ − b‖∞ (0 when stage 1 did not run)
KKT = 9               # report: the KKT certificate's max at the answer
FALLBACK = 10         # report: 1.0 when the least-squares stage ran
DEFECT = 11           # report: value_defect code when INVALID
N_FIELDS = 12

# --- slabs of Workspace.mat ---------------------------------------------------------------
NEWTON_M = 0       # M = A_F P_F⁻¹ A_Fᵀ (+ I/σ), lower triangle
NEWTON_L = 1       # its Cholesky factor
QR_B = 2           # first QR (m × nf, reflectors below the diagonal)
QR_B2 = 3          # second QR ([R₁₁ R₁₂]ᵀ, nf × rank)
S2_B = 4           # stage 2: Ãᵀ = (A_F P_F^{-1/2})ᵀ (nf × m)
N_MAT = 5

# --- slabs of Workspace.work ----------------------------------------------------------------
VECTORS = 0        # vec: the rows above
MATRICES = 1       # mat = work[MATRICES:]: the slabs above

# --- integer scratch rows (allocated on the least-squares path only) ----------------------
I_IDX = 0          # free-set column indices
I_FREE = 1         # free flags of stage 1
I_PERM = 2         # column permutation of the first QR
I_PERM2 = 3        # permutation of the second QR
N_INT = 4


class Workspace(NamedTuple):
    """The array one backend keeps for problems of one shape, and its two views (see the
    module docstring)."""

    work: np.ndarray
    vec: np.ndarray
    mat: np.ndarray


def make_workspace(m: int, n: int, *, max_iter: int, tol: float, cert_tol: float,
                   feas_tol: float, check_tol: float, warm_start: bool) -> "Workspace":
    """A zeroed workspace for A of shape (m, n) with the given settings in its record."""
    side = max(m, n, 1)
    width = max(m, 2 * n, 5, N_FIELDS, side)
    work = np.zeros((MATRICES + N_MAT, max(N_VEC, side), width))
    vec = work[VECTORS]
    r = vec[RECORD]
    r[MAX_ITER] = max_iter
    r[TOL] = tol
    r[CERT_TOL] = cert_tol
    r[FEAS_TOL] = feas_tol
    r[CHECK_TOL] = check_tol
    r[WARM_START] = float(bool(warm_start))
    return Workspace(work, vec, work[MATRICES:])


def forget(ws: "Workspace") -> None:
    """Reset the state kept between steps (λ, the stage-1 working set, the infeasible flag)."""
    ws.vec[LAM] = 0.0
    ws.vec[PATTERN] = 0.0
    ws.vec[RECORD, AFTER_INFEASIBLE] = 0.0
