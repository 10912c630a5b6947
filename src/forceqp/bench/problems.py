"""Random step problems of the iiwa's structure, for tests and solver benchmarks.

Every problem is a genuine (3.10): A = J(θ, a) of the iiwa at a random θ inside the ±2 rad
limits (lengths within ±3 cm of the true ones), the escape-velocity box at that θ with
α = 8 and ±2 rad/s velocity limits, P = 2I, q = 0.

- :func:`random_feasible_problem`: b = A ω₀ with ω₀ in the box, so the problem is feasible
  by construction; with ``active=True`` some entries of ω₀ sit on their bounds and ω₀ is
  large, so the minimum-norm solution of A ω = b usually leaves the box (active bounds).
- :func:`random_infeasible_problem`: b far outside A(box), certified infeasible by an LP
  (scipy's HiGHS) before it is returned.
"""

from __future__ import annotations

import numpy as np
import qpsolvers

from ..control.bounds import escape_velocity_bounds
from ..control.problem import step_problem
from ..robots import IiwaKinematics

TRUE_LENGTHS = np.array([0.36, 0.42, 0.40, 0.26])
_KIN: IiwaKinematics | None = None


def _kin() -> IiwaKinematics:
    global _KIN
    if _KIN is None:
        _KIN = IiwaKinematics()
    return _KIN


def random_configuration(rng: np.random.Generator, margin: float = 0.05) -> np.ndarray:
    """θ uniform in [−2 + margin, 2 − margin]^7."""
    return rng.uniform(-2.0 + margin, 2.0 - margin, 7)


def random_box(rng: np.random.Generator, theta: np.ndarray, alpha: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """The escape-velocity box at θ for ±2 rad, ±2 rad/s limits."""
    lim = np.full(7, 2.0)
    return escape_velocity_bounds(theta, -lim, lim, -lim, lim, alpha)


def random_jacobian(rng: np.random.Generator, theta: np.ndarray, rows: int) -> np.ndarray:
    a = TRUE_LENGTHS + rng.uniform(-0.03, 0.03, 4)
    return _kin().jacobian(theta, a, rows=rows)


def random_feasible_problem(rng: np.random.Generator, rows: int = 6, active: bool = False) -> qpsolvers.Problem:
    """A feasible step problem (b = A ω₀, ω₀ in the box)."""
    theta = random_configuration(rng)
    lb, ub = random_box(rng, theta)
    J = random_jacobian(rng, theta, rows)
    if active:
        w0 = rng.uniform(lb, ub)
        k = rng.integers(1, 4)
        idx = rng.choice(7, size=k, replace=False)
        w0[idx] = np.where(rng.random(k) < 0.5, lb[idx], ub[idx])
    else:
        w0 = rng.uniform(lb, ub) * rng.uniform(0.05, 0.5)
    return step_problem(J, J @ w0, lb, ub)


def is_feasible(problem: qpsolvers.Problem) -> bool:
    """LP feasibility of {A x = b, lb ≤ x ≤ ub} (scipy HiGHS)."""
    from scipy.optimize import linprog

    n = problem.P.shape[0]
    res = linprog(np.zeros(n), A_eq=problem.A, b_eq=problem.b,
                  bounds=list(zip(problem.lb, problem.ub)), method="highs")
    return res.status == 0


def random_infeasible_problem(rng: np.random.Generator, rows: int = 6) -> qpsolvers.Problem:
    """An infeasible step problem: b = A ω₀ with ω₀ well outside the box (LP-certified)."""
    while True:
        theta = random_configuration(rng)
        lb, ub = random_box(rng, theta)
        J = random_jacobian(rng, theta, rows)
        w0 = rng.uniform(-1, 1, 7) * rng.uniform(3.0, 10.0)
        pr = step_problem(J, J @ w0, lb, ub)
        if not is_feasible(pr):
            return pr
