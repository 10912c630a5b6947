"""The reference backend's answer belongs to the caller: a kept StepSolution is not changed
by the backend's later solves (it reuses one workspace), and its x, y, z_box do not share
memory with each other or with the backend."""

from __future__ import annotations

import numpy as np

from forceqp import solvers
from forceqp.bench import problems as testing
from forceqp.control.problem import StepProblemBuffer


def test_kept_answers_survive_later_solves() -> None:
    rng = np.random.default_rng(2024)
    problems = [testing.random_feasible_problem(rng, 3, active=bool(k % 2)) for k in range(6)]
    problems.append(testing.random_infeasible_problem(rng, 3))
    # oracle: each problem solved alone by a fresh backend, its arrays copied at once
    alone = []
    for pr in problems:
        sol = solvers.make("reference").solve(pr)
        alone.append((np.array(sol.x), np.array(sol.y), np.array(sol.z_box)))
    be = solvers.make("reference")
    buf = StepProblemBuffer(3, 7)
    kept = []
    for pr in problems:
        buf.problem.P[:] = pr.P
        buf.problem.q[:] = pr.q
        buf.update(pr.A, pr.b, pr.lb, pr.ub)
        kept.append(be.solve(buf.problem))
    assert any(s.info["fallback"] for s in kept)  # the compromise path is among them
    for sol, (x, y, z), pr in zip(kept, alone, problems):
        assert sol.x.shape == (7,) and sol.y.shape == (3,) and sol.z_box.shape == (7,)
        # a warm start changes the answer at most at rounding level
        np.testing.assert_allclose(sol.x, x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sol.y, y, rtol=0, atol=1e-6 * (1 + np.abs(y).max()))
        np.testing.assert_allclose(sol.z_box, z, rtol=0, atol=1e-6 * (1 + np.abs(z).max()))
    arrays = [a for s in kept for a in (s.x, s.y, s.z_box)]
    for i, a in enumerate(arrays):
        for b in arrays[i + 1:]:
            assert not np.shares_memory(a, b)
    for a in arrays:
        assert not np.shares_memory(a, be._ws.work)
