"""The RNN backends' workspace: ONE preallocated float array, its parts named.

A compiled entry point (:func:`~forceqp.solvers.rnn.integrators.run_period`,
:func:`~forceqp.solvers.rnn.converged.converge`) takes the step problem's six arrays and this
one array ``work`` — every argument costs numba's dispatcher a typing and an unboxing per call,
so the state, the settings, the work vectors and the outputs travel together — and binds each
part to its name at the top of the kernel (the integrators themselves take named vectors):

- ``vec = work[VECTORS]``: float rows, one per named quantity (the row constants below; a
  row of n entries is ``vec[ROW, :n]``, of m entries ``vec[ROW, :m]``). ``vec[X]`` and
  ``vec[LAM]`` are the network's state (x, λ), kept between steps;
- ``vec[RECORD]``: the row of named scalars (the column constants below): the settings in,
  the report of the last call out (integers and flags stored exactly as floats);
- ``work[K_MAT]``, ``work[L_MAT]``: the m × m preconditioner K = A D⁻¹ Aᵀ + δI and its
  Cholesky factor L (``[:m, :m]``; the converged backend's, and the dense network's gain).

Kernels index these by the names below, never by computed offsets. :func:`make_workspace`
allocates it once per problem shape.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .network import BOX_VIOLATION, EQ_RESIDUAL, LAMBDA_INF, N_OUT, STATIONARITY

# --- rows of vec = work[VECTORS] -------------------------------------------------------------
X = 0         # state x (n; persists)
LAM = 1       # state λ in the chapter's scaling (m; persists; y = 2λ)
DINV = 2      # D⁻¹ = 2/diag(P) (diagonal P); 2s (dense P, the preconditioner's weights)
QH = 3        # q/2
PI = 4        # π(λ) (diagonal P) or x̃(x, λ) (dense P): the point x relaxes towards
XOLD = 5      # x at the start of a sub-step (for the box hull)
XBAR = 6      # mean of x over a sub-step (exponential schemes); ε ẋ (Euler)
XSTAGE = 7    # RK4 stage state; the dense midpoint's x(t + h/2)
KX = 8        # RK4 stage slopes of x: rows KX .. KX+3
LAM_HALF = 12  # predicted λ(t + h/2) (exponential midpoint)
RATE = 13     # A x − b − ℓλ (A x̃ − b − ℓλ for dense P); the converged backend's M(·)
LSTAGE = 14   # RK4 stage λ; the converged backend's triangular-solve scratch
KL = 15       # RK4 stage slopes of λ: rows KL .. KL+3
Y = 19        # y = 2λ of the answer (m)
Z = 20        # z_box = −(P x + q + Aᵀy) of the answer (n)
SCALE = 21    # s = 1/(ρ̄ diag(P)), the dense network's diagonal metric (n)
SOLVE_TMP = 22  # scratch of the dense network's triangular solves (m)
RECORD = 23   # the named scalars (columns below)
N_VEC = 24

# --- columns of the record row vec[RECORD] ---------------------------------------------------
# report (the first four are network.finish's ``out`` indices)
assert (EQ_RESIDUAL, BOX_VIOLATION, STATIONARITY, LAMBDA_INF) == (0, 1, 2, 3)
ITERATIONS = N_OUT      # report: sub-steps done (converged backend)
DENSE = N_OUT + 1       # report: 1.0 when P was not diagonal (the dense network ran)
# settings of rnn
NSUB = N_OUT + 2        # sub-steps per period
H_OVER_EPS = N_OUT + 3  # r = h/ε
METHOD = N_OUT + 4      # integrator id (integrators.INTEGRATORS)
LEAK = N_OUT + 5        # ℓ
CLAMP = N_OUT + 6       # c (0 or inf: off)
PROJECT_STATE = N_OUT + 7  # 1.0: clip the carried x into the new box first
# settings of rnn-converged
MAX_SUB = N_OUT + 8     # sub-step limit
DTAU = N_OUT + 9        # pseudo-step Δτ
PRECOND = N_OUT + 10    # 1.0: precondition the λ equation
TOL = N_OUT + 11        # stopping tolerance
CHECK_EVERY = N_OUT + 12  # sub-steps between checks
N_FIELDS = N_OUT + 13

# --- slabs of work -----------------------------------------------------------------------------
VECTORS = 0
K_MAT = 1     # K = A D⁻¹ Aᵀ + δI (m × m)
L_MAT = 2     # its Cholesky factor
N_SLABS = 3


class Workspace(NamedTuple):
    """The array one backend keeps for problems of one shape, and the views the Python side
    reads (each cut to its length)."""

    work: np.ndarray
    record: np.ndarray
    x: np.ndarray
    lam: np.ndarray
    y: np.ndarray
    z: np.ndarray


def make_workspace(n: int, m: int) -> Workspace:
    """A zeroed workspace for n variables and m equality rows (settings 0: write them)."""
    width = max(n, m, N_FIELDS, 1)
    work = np.zeros((N_SLABS, max(N_VEC, m), width))
    vec = work[VECTORS]
    return Workspace(work, vec[RECORD], vec[X, :n], vec[LAM, :m], vec[Y, :m], vec[Z, :n])
