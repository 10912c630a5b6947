"""The accuracy observer against an independent solve of the same step problems.

In a closed loop with the RNN (which is not exact), every step's problem (3.10) and the
backend's ω are copied out; Clarabel, called directly through qpsolvers with tight
tolerances, solves each problem again. sol_err = ‖ω − ω*‖∞ and
obj_gap = (ωᵀω − ω*ᵀω*)/max(1, ω*ᵀω*) must match the observer's records on every step both
solve exactly.
"""

from __future__ import annotations

import numpy as np
import qpsolvers
import scipy.sparse as sp

from forceqp.bench.accuracy import AccuracyObserver
from forceqp.scenario import load_scenario
from forceqp.loop import Simulation


class Recorder:
    def __init__(self) -> None:
        self.problems: list[tuple[np.ndarray, ...]] = []
        self.omega: list[np.ndarray] = []

    def __call__(self, k, problem, solution, omega_applied, fallback) -> None:
        self.problems.append(tuple(np.array(v, dtype=float, copy=True)
                                   for v in (problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub)))
        self.omega.append(np.array(solution.x[:7], dtype=float, copy=True))


def test_sol_err_and_obj_gap_match_an_independent_clarabel_solve():
    sc = load_scenario("circle").with_overrides(duration=0.4)
    rec = Recorder()
    acc = AccuracyObserver(sc.steps, chain=rec)
    Simulation(sc, "rnn").run(observer=acc)
    checked, large = 0, 0
    for k, ((P, q, A, b, lb, ub), w) in enumerate(zip(rec.problems, rec.omega)):
        x = qpsolvers.solve_qp(sp.csc_matrix(P), q, A=sp.csc_matrix(A), b=b, lb=lb, ub=ub, solver="clarabel",
                               tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        if x is None or not acc.ref_optimal[k]:
            continue  # an infeasible step: ω* is the least-squares compromise, not a QP optimum
        if np.abs(A @ x - b).max() > 1e-9:
            continue
        sol_err = np.abs(w - x).max()
        obj_gap = (w @ w - x @ x) / max(1.0, x @ x)
        assert abs(acc.sol_err[k] - sol_err) <= 1e-6, k
        assert abs(acc.obj_gap[k] - obj_gap) <= 1e-6, k
        checked += 1
        large += sol_err > 1e-4
    assert checked >= 0.5 * sc.steps
    assert large >= 10, "the RNN must differ from the optimum on some steps for this test to bite"
