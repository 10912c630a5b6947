"""Accuracy of a backend against the exact solution, on the very problem it saw, every step.

:class:`AccuracyObserver` is a simulator observer (``observer(k, problem, solution,
omega_applied, fallback)``, called after the timed part of each step, so it never counts in
``step_us``). At every step it solves the same step problem (3.10) — the same
``qpsolvers.Problem`` object, before the loop rewrites it — with its own
``make("reference", profile="high")`` instance (separate warm-start state from any backend in
the loop) and records, with ω = the backend's own output ``solution.x[:n]`` (n = the arm's joint
count, the size of the applied ω; not the applied fallback):

    sol_err = ‖ω − ω*‖∞,                       obj_gap = (ωᵀω − ω*ᵀω*) / max(1, ω*ᵀω*),

where ω* is the reference's optimum when its status is ``optimal``; otherwise (the equality
misses the box, an infeasible step) ω* is the lexicographic least-squares compromise of
:func:`forceqp.solvers.reference.least_squares_in_box`, i.e. the loop's own fallback step.
A non-finite ω gives sol_err = obj_gap = +inf.

obj_gap uses the objective of (3.10), ωᵀω (= ½xᵀPx with P = 2I); for the relaxed variant the
comparison is still on the joint velocities x[:n] only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..solvers.base import StepSolution, Status
from ..solvers import make
from ..solvers.reference import least_squares_in_box


class AccuracyObserver:
    """Records sol_err and obj_gap (see module docstring) for steps 0 … steps−1.

    Args:
        steps: number of control steps (arrays are preallocated; extra steps are ignored).
        chain: another observer to call after this one (or None).

    Attributes:
        sol_err, obj_gap: float arrays of length ``steps`` (NaN for steps not reached).
        ref_status: status code of the reference per step (0 optimal, else not).
    """

    def __init__(self, steps: int, chain: Any = None) -> None:

        self._ref = make("reference", profile="high")
        self._lsq = least_squares_in_box
        self.sol_err = np.full(steps, np.nan)
        self.obj_gap = np.full(steps, np.nan)
        self.ref_optimal = np.zeros(steps, dtype=bool)
        self._chain = chain
        self._optimal = Status.OPTIMAL

    def __call__(self, k: int, problem: Any, solution: StepSolution, omega_applied: np.ndarray,
                 fallback: int) -> None:
        if k < self.sol_err.shape[0]:
            ref = self._ref.solve(problem)
            ok = ref.status is self._optimal
            if not ok:
                ref = self._lsq(problem)
            n = omega_applied.shape[0]  # the arm's joints (a relaxed problem adds slacks)
            ws = ref.x[:n]
            w = solution.x[:n]
            if np.isfinite(w).all() and np.isfinite(ws).all():
                nn = float(ws @ ws)
                self.sol_err[k] = float(np.abs(w - ws).max())
                self.obj_gap[k] = (float(w @ w) - nn) / max(1.0, nn)
            else:
                self.sol_err[k] = math.inf
                self.obj_gap[k] = math.inf
            self.ref_optimal[k] = ok
        if self._chain is not None:
            self._chain(k, problem, solution, omega_applied, fallback)
