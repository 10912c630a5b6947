"""The one solve() of the native adapters (forceqp.solvers.native) and the one residual
function (forceqp.solvers.residual).

- A native exception inside any adapter's call is status ``error`` naming the exception, x = 0,
  and the adapter's native object is dropped and rebuilt on the next step (which then solves);
  Clarabel's Rust panics (a BaseException) are caught, KeyboardInterrupt never is.
- The residuals against plain numpy (the oracle), non-finite x → inf, never a silent 0.
"""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from forceqp import solvers
from forceqp.solvers import Status, box_violation, eq_residual
from forceqp.solvers.check import residuals as check_residuals
from forceqp.solvers.residual import box_gap, residuals
from forceqp.bench.problems import random_feasible_problem


class _Boom:
    """A native object whose every method raises ``exc``."""

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc

    def __getattr__(self, name):
        def f(*args, **kwargs):
            raise self.exc
        return f


class _Panic(BaseException):
    """Stands for pyo3's PanicException, which derives from BaseException."""


#: backend → the attribute holding its native object
NATIVE_OBJECT = {"osqp": "_solver", "proxqp": "_qp", "clarabel": "_solver"}


@pytest.mark.parametrize("name", sorted(NATIVE_OBJECT))
def test_a_native_exception_is_an_error_and_the_object_is_rebuilt(name):
    pr = random_feasible_problem(np.random.default_rng(1), 6)
    be = solvers.make(name, profile="high")
    first = be.solve(pr)
    assert first.status is Status.OPTIMAL
    exc = _Panic("rust panicked") if name == "clarabel" else RuntimeError("boom")
    setattr(be, NATIVE_OBJECT[name], _Boom(exc))
    sol = be.solve(pr)
    assert sol.status is Status.ERROR and np.all(sol.x == 0.0)
    assert sol.info["error"] == f"{type(exc).__name__}: {exc}"
    assert getattr(be, NATIVE_OBJECT[name]) is None  # dropped
    again = be.solve(pr)
    assert again.status is Status.OPTIMAL and again.info.get("rebuilt")
    assert np.max(np.abs(again.x - first.x)) < 1e-7


@pytest.mark.parametrize("name", sorted(NATIVE_OBJECT))
def test_keyboard_interrupt_is_not_swallowed(name):
    pr = random_feasible_problem(np.random.default_rng(1), 6)
    be = solvers.make(name)
    be.solve(pr)
    setattr(be, NATIVE_OBJECT[name], _Boom(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        be.solve(pr)


def test_a_qpsolvers_exception_is_an_error_naming_the_solver(monkeypatch):
    from forceqp.solvers import qpsolvers_

    pr = random_feasible_problem(np.random.default_rng(1), 6)
    be = solvers.make("qpsolvers:daqp")

    def boom(*args, **kwargs):
        raise ValueError("native said no")

    monkeypatch.setattr(qpsolvers_.qpsolvers, "solve_problem", boom)
    sol = be.solve(pr)
    assert sol.status is Status.ERROR and np.all(sol.x == 0.0)
    assert sol.info == {"error": "ValueError: native said no", "solver": "daqp"}


def test_residuals_against_numpy():
    rng = np.random.default_rng(0)
    for trial in range(200):
        m, n = int(rng.integers(0, 7)), int(rng.integers(1, 10))
        A, b, x = rng.standard_normal((m, n)), rng.standard_normal(m), rng.standard_normal(n)
        lb, ub = -rng.random(n), rng.random(n)
        lb[rng.random(n) < 0.2] = -np.inf
        ub[rng.random(n) < 0.2] = np.inf
        eq = np.max(np.abs(A @ x - b)) if m else 0.0
        box = max(0.0, np.max(lb - x), np.max(x - ub))
        got = residuals(A, b, lb, ub, x)
        assert got[0] == pytest.approx(eq, rel=1e-12, abs=1e-15) and got[1] == box
        assert box_gap(lb, ub, x) == box
        pr = qpsolvers.Problem(np.eye(n), np.zeros(n), None, None, A, b, lb, ub)
        assert eq_residual(pr, x) == got[0] and box_violation(pr, x) == got[1]
    assert check_residuals is residuals  # one function, re-exported by the check


def test_residuals_of_a_non_finite_x_are_infinite():
    """A NaN x is infinitely far from feasible, never 0 (Python's max(0, nan) would say 0)."""
    n = 4
    A, b = np.ones((2, n)), np.zeros(2)
    lb, ub = -np.ones(n), np.ones(n)
    pr = qpsolvers.Problem(np.eye(n), np.zeros(n), None, None, A, b, lb, ub)
    for bad in (np.nan, np.inf):
        x = np.zeros(n)
        x[2] = bad
        assert residuals(A, b, lb, ub, x) == (np.inf, np.inf)
        assert eq_residual(pr, x) == np.inf and box_violation(pr, x) == np.inf
    no_rows = qpsolvers.Problem(np.eye(n), np.zeros(n), lb=lb, ub=ub)
    assert eq_residual(no_rows, np.zeros(n)) == 0.0
    assert box_violation(qpsolvers.Problem(np.eye(n), np.zeros(n)), np.full(n, 5.0)) == 0.0
