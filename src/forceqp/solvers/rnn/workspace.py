"""The RNN backends' preallocated arrays, with their rows named.

The compiled entry points (:func:`~forceqp.solvers.rnn.integrators.run_period`,
:func:`~forceqp.solvers.rnn.converged.converge`) take the work vectors as two stacked arrays
— one Python→numba argument each, which keeps the per-call dispatch cheap — and bind each
row to its name at the top of the kernel; the integrators themselves take named vectors.
The rows are the constants below; :class:`Workspace` allocates them once per problem shape.
"""

from __future__ import annotations

import numpy as np

from .network import N_OUT

# Rows of the (N_ROWS_N, n) array ``vn``.
DINV = 0      # D⁻¹ = 2/diag(P)
QH = 1        # q/2
PI = 2        # π(λ) = P_Ω(−D⁻¹(q/2 + Aᵀλ))
XOLD = 3      # x at the start of a sub-step (for the box hull)
XBAR = 4      # mean of x over a sub-step (exponential schemes); ε ẋ (Euler)
XSTAGE = 5    # RK4 stage state
KX = 6        # RK4 stage slopes of x: rows KX .. KX+3
N_ROWS_N = KX + 4

# Rows of the (N_ROWS_M, m) array ``vm``.
LAM_HALF = 0  # predicted λ(t + h/2) (exponential midpoint)
RATE = 1      # A x − b − ℓλ; the converged backend's M(Ax − b)
LSTAGE = 2    # RK4 stage λ; the converged backend's triangular-solve scratch
KL = 3        # RK4 stage slopes of λ: rows KL .. KL+3
N_ROWS_M = KL + 4


class Workspace:
    """Every array an RNN kernel writes besides the state, for n variables and m rows.

    Attributes:
        vn, vm: the stacked work vectors (rows above).
        y, z: the equality and box multipliers of the last solve (base convention).
        out: the scalar results (:data:`~forceqp.solvers.rnn.network.EQ_RESIDUAL`, ...).
        K, L: A D⁻¹ Aᵀ + δI and its Cholesky factor (the converged backend's preconditioner).
        iterations: sub-steps done by the converged backend (one int64).
    """

    def __init__(self, n: int, m: int) -> None:
        self.n, self.m = n, m
        self.vn = np.zeros((N_ROWS_N, n))
        self.vm = np.zeros((N_ROWS_M, m))
        self.y = np.zeros(m)
        self.z = np.zeros(n)
        self.out = np.zeros(N_OUT)
        self.K = np.zeros((m, m))
        self.L = np.zeros((m, m))
        self.iterations = np.zeros(1, dtype=np.int64)

    def scratch(self) -> "Workspace":
        """A fresh workspace of the same shape (for a throw-away warm-up call)."""
        return Workspace(self.n, self.m)
