"""The per-step QP, eq. (3.10), as a ``qpsolvers.Problem`` — the one thing every backend receives.

    min_ω  ωᵀω    s.t.   J(θ, â) ω = ẋ̂_r,    lb ≤ ω ≤ ub

in qpsolvers' form ``min ½ xᵀ P x + qᵀ x  s.t.  A x = b,  lb ≤ x ≤ ub`` with

    P = 2 I   (so that ½ xᵀ P x = ωᵀω, the chapter's H, and the equality multipliers are the
               λ of its Lagrangian L = ωᵀω + λᵀ(J ω − ẋ̂_r)),   q = 0,
    A = J(θ, â) (m × 7, m = 6 for the "pose" task, 3 for "position"),   b = ẋ̂_r,
    lb, ub = the escape-velocity box (:mod:`forceqp.control.bounds`).

Relaxed variant (``relaxed=True``): always feasible, with slack δ ∈ R^m on the equality,

    min ωᵀω + ρ δᵀδ   s.t.   J ω − δ = ẋ̂_r,   lb ≤ ω ≤ ub,

i.e. x = [ω; δ], P = diag(2 I_7, 2ρ I_m), A = [J, −I_m], δ unbounded (±inf in lb/ub).
The joint velocities are always ``x[:7]``.

:class:`StepProblemBuffer` owns one preallocated ``Problem`` and rewrites its arrays in place
each step (no allocation in the loop); :func:`step_problem` is the allocating one-shot form.
"""

from __future__ import annotations

import numpy as np
import qpsolvers

#: Default slack weight ρ of the relaxed problem.
RELAXED_RHO = 1.0e6


class StepProblemBuffer:
    """A preallocated step problem for ``rows`` task rows and ``n`` joints.

    Attributes:
        problem: the ``qpsolvers.Problem`` whose arrays :meth:`update` overwrites; backends
            receive this object every step (the same object, new data).
        n: number of joint variables; ``solution.x[:n]`` is ω.
        relaxed, rho: the relaxed variant and its slack weight.
    """

    def __init__(self, rows: int, n: int = 7, relaxed: bool = False, rho: float = RELAXED_RHO) -> None:
        if rows < 1 or n < 1:
            raise ValueError("rows and n must be positive")
        self.rows, self.n, self.relaxed, self.rho = rows, n, relaxed, float(rho)
        nv = n + rows if relaxed else n
        P = 2.0 * np.eye(nv)
        A = np.zeros((rows, nv))
        lb = np.full(nv, -np.inf)
        ub = np.full(nv, np.inf)
        if relaxed:
            P[n:, n:] *= self.rho
            A[:, n:] = -np.eye(rows)
        self.problem = qpsolvers.Problem(P, np.zeros(nv), None, None, A, np.zeros(rows), lb, ub)

    def update(self, J: np.ndarray, xdot_r: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> qpsolvers.Problem:
        """Write J(θ, â), ẋ̂_r and the box into the problem's arrays; return the problem."""
        pr, n = self.problem, self.n
        pr.A[:, :n] = J
        pr.b[:] = xdot_r
        pr.lb[:n] = lb
        pr.ub[:n] = ub
        return pr


def step_problem(
    J: np.ndarray,
    xdot_r: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    relaxed: bool = False,
    rho: float = RELAXED_RHO,
) -> qpsolvers.Problem:
    """Build a fresh step problem (3.10) from J (m×n), ẋ̂_r (m), lb, ub (n)."""
    J = np.asarray(J, dtype=float)
    buf = StepProblemBuffer(J.shape[0], J.shape[1], relaxed=relaxed, rho=rho)
    return buf.update(J, np.asarray(xdot_r, float), np.asarray(lb, float), np.asarray(ub, float))
