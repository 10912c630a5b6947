"""Regression cases of the reference backend's honesty (issue 10), each answer checked independently.

The step problems of ``cases/step_qp_traps.npz`` (P = 2I, q = 0, 7 variables; see
cases/README.md) were found by a fuzz: warm-started from an unrelated problem, the reference
returned ``optimal`` with ‖A ω − b‖∞ up to 0.37, and ``optimal`` on an LP-infeasible problem.
Every answer here is judged without the backend's own certificate: residuals with numpy,
feasibility with scipy's LP, the optimum against DAQP called directly.
"""

from __future__ import annotations

from pathlib import Path

import daqp
import numpy as np
import pytest
import qpsolvers
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from forceqp.bench import problems as testing
from forceqp.control.problem import step_problem
from forceqp.solvers import Status
from forceqp.solvers.base import CHECK_TOL
from forceqp.solvers.reference import ReferenceBackend, least_squares_in_box

CASES = Path(__file__).resolve().parents[1] / "data" / "step_qp_traps.npz"


def _case(name: str) -> qpsolvers.Problem:
    with np.load(CASES) as data:
        return step_problem(data[f"{name}_A"], data[f"{name}_b"], data[f"{name}_lb"], data[f"{name}_ub"])


def _lp_gap(pr) -> float:
    """min over the box of ‖A x − b‖∞ (scipy HiGHS LP in (x, t))."""
    m, n = pr.A.shape
    c = np.r_[np.zeros(n), 1.0]
    A_ub = np.block([[pr.A, -np.ones((m, 1))], [-pr.A, -np.ones((m, 1))]])
    b_ub = np.r_[pr.b, -pr.b]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=list(zip(pr.lb, pr.ub)) + [(0, None)], method="highs")
    assert res.status == 0
    return float(res.fun)


def _daqp(pr) -> tuple[np.ndarray, int]:
    """DAQP's own answer (x, exitflag) to (3.10): box as simple bounds, A x = b as sense-5 rows."""
    m, n = pr.A.shape
    bu = np.r_[pr.ub, pr.b]
    bl = np.r_[pr.lb, pr.b]
    sense = np.r_[np.zeros(n), np.full(m, 5)].astype(np.int32)
    x, _, flag, _ = daqp.solve(np.array(pr.P), np.array(pr.q), np.array(pr.A), bu, bl, sense)
    return np.asarray(x), int(flag)


def _independent_certificate(pr, sol) -> dict[str, float]:
    """Residuals of (3.10) at the backend's (x, y, z_box), computed here with numpy:
    ‖A x − b‖∞, the box violation, the stationarity ‖P x + q + Aᵀy + z‖∞ relative to
    1 + ‖Aᵀy‖∞, and max |z_i|·min(1, distance of x_i to the bound z_i's sign names)."""
    x, y, z = sol.x, sol.y, sol.z_box
    stat = pr.P @ x + pr.q + pr.A.T @ y + z
    dist = np.abs(np.where(z > 0, pr.ub - x, np.where(z < 0, x - pr.lb, 0.0)))
    return {"eq": float(np.max(np.abs(pr.A @ x - pr.b))),
            "box": float(max(0.0, np.max(pr.lb - x), np.max(x - pr.ub))),
            "stationarity": float(np.max(np.abs(stat))) / (1.0 + float(np.max(np.abs(pr.A.T @ y)))),
            "complementarity": float(np.max(np.abs(z) * np.minimum(1.0, dist)))}


def _assert_honest(pr, sol, profile: str) -> None:
    """An ``optimal`` answer must pass the independent checks at the profile's tolerance and
    match DAQP's optimum; any other status must not hide a certified optimum."""
    tol = CHECK_TOL[profile]
    if sol.status is Status.OPTIMAL:
        c = _independent_certificate(pr, sol)
        assert c["eq"] <= min(tol, 1e-9), c
        assert c["box"] <= 1e-12, c
        assert c["stationarity"] <= 1e-9, c
        assert c["complementarity"] <= 1e-9, c
        x_d, flag = _daqp(pr)
        assert flag in (1, 2)
        # same optimum: objective ‖x‖² (P = 2I, q = 0) to DAQP's, x to 1e-6
        assert abs(sol.x @ sol.x - x_d @ x_d) <= 1e-6 * (1 + x_d @ x_d)
        assert np.max(np.abs(sol.x - x_d)) <= 1e-6
    else:
        assert sol.status in (Status.INACCURATE, Status.INFEASIBLE), sol.status


@pytest.mark.parametrize("profile", ["default", "high"])
@pytest.mark.parametrize("first, second", [("F2_852", "F2_853"), ("F4_77", "F4_78")])
def test_warm_start_from_an_unrelated_problem(first: str, second: str, profile: str) -> None:
    """The fuzz's pairs on one backend: each answer honest; the second (feasible, DAQP solves
    it) must come back ``optimal`` and exact after the failed warm start is retried cold."""
    be = ReferenceBackend(profile=profile)
    for name in (first, second):
        pr = _case(name)
        sol = be.solve(pr)
        _assert_honest(pr, sol, profile)
    assert _lp_gap(pr) <= 1e-9
    assert sol.status is Status.OPTIMAL, (second, sol.status, sol.info)
    fresh = ReferenceBackend(profile=profile).solve(pr)
    assert fresh.status is Status.OPTIMAL
    np.testing.assert_allclose(sol.x, fresh.x, atol=1e-9)


@pytest.mark.parametrize("profile", ["default", "high"])
def test_lp_infeasible_is_not_optimal(profile: str) -> None:
    """F4_159 misses the box by 1.3e-4 (LP): never ``optimal``, fresh or after F4_78."""
    pr = _case("F4_159")
    gap = _lp_gap(pr)
    assert 1e-4 < gap < 2e-4, gap
    fresh, warm = ReferenceBackend(profile=profile), ReferenceBackend(profile=profile)
    warm.solve(_case("F4_78"))
    for be in (fresh, warm):
        sol = be.solve(pr)
        assert sol.status is not Status.OPTIMAL, sol.info
        assert np.all(sol.x >= pr.lb) and np.all(sol.x <= pr.ub)
        assert np.max(np.abs(pr.A @ sol.x - pr.b)) >= gap - 1e-9  # it cannot do better than the LP
    ls = least_squares_in_box(pr)
    assert abs(ls.info["stage1_residual"] - gap) <= 0.2 * gap


def _problem_without_equalities_but_b():
    pr = testing.random_feasible_problem(np.random.default_rng(1), 3)
    pr.A = None
    return pr


def _problem_with_1d_A():
    pr = testing.random_feasible_problem(np.random.default_rng(2), 3)
    pr.A = pr.A[0].copy()
    pr.b = pr.b[:1].copy()
    return pr


def _problem_with_column_b():
    pr = testing.random_feasible_problem(np.random.default_rng(3), 3)
    pr.b = pr.b.reshape(-1, 1).copy()
    return pr


def _problem_with_empty_box():
    pr = testing.random_feasible_problem(np.random.default_rng(4), 3)
    pr.lb[2] = pr.ub[2] + 1e-9
    return pr


@pytest.mark.parametrize("make_bad", [_problem_without_equalities_but_b, _problem_with_1d_A,
                                      _problem_with_column_b, _problem_with_empty_box])
def test_bad_input_is_an_error(make_bad) -> None:
    """Bad input is never ``optimal``: status error with a message, x = 0, for the backend
    (fresh, and after a good step on the same shape) and for least_squares_in_box."""
    warm = ReferenceBackend()
    warm.solve(testing.random_feasible_problem(np.random.default_rng(9), 3))
    for sol in (ReferenceBackend().solve(make_bad()), warm.solve(make_bad()), least_squares_in_box(make_bad())):
        assert sol.status is Status.ERROR
        assert sol.info["error"]
        assert np.all(sol.x == 0)


def _unrelated_problem(rng: np.random.Generator, family: int) -> qpsolvers.Problem:
    """One of: feasible (inactive / active bounds), infeasible, near-singular θ (two joints
    ≈ 1e-11, as F4_77), a degenerate box (entries of zero width), b scaled by 1e3."""
    rows = 3 if rng.uniform() < 0.5 else 6
    if family == 0:
        return testing.random_feasible_problem(rng, rows, active=bool(rng.integers(2)))
    if family == 1:
        return testing.random_infeasible_problem(rng, rows)
    if family == 2:
        theta = testing.random_configuration(rng)
        theta[[3, 5]] = rng.uniform(-1e-11, 1e-11, 2)
        A = testing.random_jacobian(rng, theta, rows)
        lb, ub = testing.random_box(rng, theta)
        w = rng.uniform(lb, ub) * (1.0 if rng.uniform() < 0.5 else 1.6)
        return step_problem(A, A @ w, lb, ub)
    pr = testing.random_feasible_problem(rng, rows, active=True)
    if family == 3:
        k = rng.choice(7, 2, replace=False)
        w = np.clip(np.linalg.lstsq(pr.A, pr.b, rcond=None)[0], pr.lb, pr.ub)
        pr.lb[k] = pr.ub[k] = w[k]
        return step_problem(pr.A, pr.A @ np.clip(w, pr.lb, pr.ub), pr.lb, pr.ub)
    return step_problem(pr.A, 1e3 * pr.b, pr.lb, pr.ub)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), profile=st.sampled_from(["default", "high"]))
def test_sequences_of_unrelated_problems_never_yield_a_false_optimal(seed: int, profile: str) -> None:
    """Random sequences (12 problems, all families mixed) on ONE warm backend: every
    ``optimal`` passes the independent certificate at the profile's tolerance."""
    rng = np.random.default_rng(seed)
    be = ReferenceBackend(profile=profile)
    for _ in range(12):
        pr = _unrelated_problem(rng, int(rng.integers(5)))
        sol = be.solve(pr)
        assert sol.status is not Status.ERROR
        if sol.status is Status.OPTIMAL:
            c = _independent_certificate(pr, sol)
            assert c["eq"] <= min(CHECK_TOL[profile], 1e-9 * (1 + np.max(np.abs(pr.b)))), c
            assert c["box"] <= 1e-12 and c["stationarity"] <= 1e-9 and c["complementarity"] <= 1e-9, c
