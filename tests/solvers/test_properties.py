"""Property tests (hypothesis) of the step problem (3.10) and of every backend.

Generated data: random θ inside the limits (and slightly beyond them), random task rows and
references ẋ̂_r (feasible ones b = Jω₀ with ω₀ in the box, and arbitrary ones), near-singular
Jacobians (the iiwa near its stretched/upright singularities, and synthetic J = U S Vᵀ with
singular values down to 1e-12), box widths near zero and lb == ub. Properties:

* building the problem never crashes: :func:`forceqp.control.bounds.escape_velocity_bounds` always
  returns finite lb ≤ ub inside the velocity limits (also for θ beyond a limit), and
  :func:`forceqp.control.problem.step_problem` / :class:`~forceqp.control.problem.StepProblemBuffer` give the
  documented arrays (P = 2I, or diag(2I, 2ρI) relaxed; A = J or [J, −I]);
* every backend of ``forceqp.solvers.available()`` returns a finite x of the right size and a
  :class:`Status`; a status ``optimal`` passes the residual check (‖Ax − b‖∞ and the box
  violation ≤ the backend's ``check_tol``), so it is consistent with the ``reference``: where
  the reference certifies the step infeasible by more than the tolerance, nobody claims
  ``optimal``; and the iteration count stays within the backend's iteration limit.

Deterministic: ``derandomize=True`` (examples derived from the test's name), bounded example
counts so the file runs in well under a minute.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from forceqp import solvers
from forceqp.control.bounds import escape_velocity_bounds
from forceqp.control.problem import RELAXED_RHO, StepProblemBuffer, step_problem
from forceqp.robots import IiwaKinematics
from forceqp.solvers.base import Status, box_violation, eq_residual
from forceqp.solvers.check import check_step_problem

TRUE_LENGTHS = np.array([0.36, 0.42, 0.40, 0.26])
LIM = 2.0
KIN = IiwaKinematics()

SETTINGS = settings(derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

#: Backends whose reported ``iterations`` count is bounded by one setting (name → key); the
#: others report sub-solver or multi-stage counts (reference) or none (quadprog, scs, highs).
ITERATION_LIMIT = {
    "osqp": "max_iter", "qpsolvers:osqp": "max_iter", "clarabel": "max_iter",
    "qpsolvers:clarabel": "max_iter", "qpsolvers:piqp": "max_iter", "qpsolvers:daqp": "iter_limit",
    "rnn": "substeps", "rnn-converged": "max_substeps",
}


_BACKENDS: dict[str, solvers.Backend] = {}


def backend(name: str) -> solvers.Backend:
    if name not in _BACKENDS:
        _BACKENDS[name] = solvers.make(name)
    be = _BACKENDS[name]
    be.reset()  # examples are unrelated: no warm start across them
    return be


def floats(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def vec(n: int, lo: float, hi: float):
    return st.lists(floats(lo, hi), min_size=n, max_size=n).map(np.array)


# --------------------------------------------------------------------------------------
# strategies


@st.composite
def configurations(draw):
    """θ inside [−2, 2]^7 — uniform, or near a singularity (θ2, θ4, θ6 ≈ 0: arm aligned)."""
    if draw(st.booleans()):
        return draw(vec(7, -LIM, LIM))
    theta = draw(vec(7, -LIM, LIM))
    eps = draw(st.sampled_from([0.0, 1e-12, 1e-8, 1e-5, 1e-3]))
    for j in draw(st.lists(st.sampled_from([1, 3, 5]), min_size=1, max_size=3, unique=True)):
        theta[j] = eps * draw(st.sampled_from([-1.0, 1.0]))
    return theta


@st.composite
def jacobians(draw, rows: int):
    """The iiwa's J(θ, a) (a within ±3 cm), or a synthetic J with tiny singular values."""
    if draw(st.booleans()):
        theta = draw(configurations())
        a = TRUE_LENGTHS + draw(vec(4, -0.03, 0.03))
        return KIN.jacobian(theta, a, rows=rows)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.normal(size=(rows, rows)))
    V, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    s = np.sort(rng.uniform(0.1, 2.0, rows))[::-1]
    k = draw(st.integers(0, rows))  # the smallest k singular values become tiny
    if k:
        s[rows - k:] = draw(st.sampled_from([0.0, 1e-12, 1e-9, 1e-6]))
    return U @ np.diag(s) @ V[:rows]


@st.composite
def boxes(draw, degenerate: bool):
    """An escape-velocity box at random θ (α = 8, ±2 rad/s), or (``degenerate``) a box of
    widths in {0, 1e-12, 1e-8, 1e-4} around random centres (lb == ub for width 0)."""
    if not degenerate:
        theta = draw(configurations())
        lim = np.full(7, LIM)
        return escape_velocity_bounds(theta, -lim, lim, -lim, lim, 8.0)
    c = draw(vec(7, -1.5, 1.5))
    w = np.array([draw(st.sampled_from([0.0, 0.0, 1e-12, 1e-8, 1e-4, 0.5])) for _ in range(7)])
    return c - w, c + w


@st.composite
def step_problems(draw, degenerate: bool = False):
    rows = draw(st.sampled_from([3, 6]))
    J = draw(jacobians(rows))
    lb, ub = draw(boxes(degenerate))
    if draw(st.booleans()):  # feasible by construction: b = J ω₀, ω₀ in the box
        t = draw(vec(7, 0.0, 1.0))
        b = J @ (lb + t * (ub - lb))
    else:
        b = draw(vec(rows, -3.0, 3.0))
    relaxed = draw(st.booleans())
    return step_problem(J, b, lb, ub, relaxed=relaxed), relaxed


# --------------------------------------------------------------------------------------
# building the problem


@SETTINGS
@given(theta=vec(7, -2.5, 2.5), alpha=floats(0.1, 100.0),
       vmax=floats(1e-3, 5.0), beyond=st.sampled_from([0.0, 1e-12, 1e-6, 1e-3, 0.1, 0.5]))
def test_escape_box_is_never_empty(theta, alpha, vmax, beyond):
    """lb ≤ ub, finite, inside the velocity limits — for θ inside, on or beyond a limit."""
    lim = np.full(7, LIM)
    theta = theta.copy()
    theta[0] = LIM + beyond
    theta[1] = -LIM - beyond
    vl = np.full(7, vmax)
    lb, ub = escape_velocity_bounds(theta, -lim, lim, -vl, vl, alpha)
    assert np.isfinite(lb).all() and np.isfinite(ub).all()
    assert np.all(lb <= ub)
    assert np.all(lb >= -vl) and np.all(ub <= vl)
    inside = (theta >= -lim) & (theta <= lim)
    assert np.all(lb[inside] <= 0.0) and np.all(ub[inside] >= 0.0)  # ω = 0 stays allowed
    # beyond a limit the box only allows moving back towards the range
    assert np.all(ub[theta > lim] < 0.0) and np.all(lb[theta < -lim] > 0.0)
    buf_lb, buf_ub = np.empty(7), np.empty(7)
    escape_velocity_bounds(theta, -lim, lim, -vl, vl, alpha, buf_lb, buf_ub)
    np.testing.assert_array_equal(buf_lb, lb)
    np.testing.assert_array_equal(buf_ub, ub)


@SETTINGS
@given(data=st.data())
def test_step_problem_builds_the_documented_arrays(data):
    rows = data.draw(st.sampled_from([3, 6]))
    J = data.draw(jacobians(rows))
    lb, ub = data.draw(boxes(data.draw(st.booleans())))
    b = data.draw(vec(rows, -10.0, 10.0))
    for relaxed in (False, True):
        pr = step_problem(J, b, lb, ub, relaxed=relaxed)
        nv = 7 + rows if relaxed else 7
        assert pr.P.shape == (nv, nv) and pr.A.shape == (rows, nv) and pr.q.shape == (nv,)
        d = np.full(nv, 2.0)
        if relaxed:
            d[7:] *= RELAXED_RHO
            np.testing.assert_array_equal(pr.A[:, 7:], -np.eye(rows))
            assert np.all(np.isinf(pr.lb[7:])) and np.all(np.isinf(pr.ub[7:]))
        np.testing.assert_array_equal(pr.P, np.diag(d))
        np.testing.assert_array_equal(pr.A[:, :7], J)
        np.testing.assert_array_equal(pr.b, b)
        np.testing.assert_array_equal(pr.lb[:7], lb)
        np.testing.assert_array_equal(pr.ub[:7], ub)
        assert not np.any(pr.q)
        buf = StepProblemBuffer(rows, relaxed=relaxed)
        same = buf.update(J, b, lb, ub)
        assert same is buf.problem
        np.testing.assert_array_equal(same.A, pr.A)
        np.testing.assert_array_equal(same.P, pr.P)


# --------------------------------------------------------------------------------------
# every backend


def check_backend(name: str, problem, relaxed: bool, ref) -> None:
    be = backend(name)
    sol = be.solve(problem)  # must not raise
    n = problem.P.shape[0]
    assert isinstance(sol.status, Status), name
    x = np.asarray(sol.x, float)
    assert x.shape == (n,), (name, x.shape)
    assert np.isfinite(x).all(), (name, sol.status, sol.info)
    tol = be.check_tol
    if sol.status is Status.OPTIMAL:
        eq, box = eq_residual(problem, x), box_violation(problem, x)
        assert eq <= tol and box <= tol, (name, "optimal but", eq, box)
        # consistency with the reference: a certified infeasible step has no optimum
        if ref.status is Status.INFEASIBLE:
            r1 = ref.info.get("stage1_residual", 0.0)
            assert r1 <= tol, (name, "optimal where reference certifies infeasible", r1)
    key = ITERATION_LIMIT.get(name)
    if key is not None:
        assert 0 <= sol.iterations <= int(be.settings[key]), (name, sol.iterations)


def reference_of(problem):
    ref = backend("reference").solve(problem)
    assert np.isfinite(ref.x).all()
    assert ref.status in (Status.OPTIMAL, Status.INFEASIBLE, Status.INACCURATE)
    return ref


@pytest.mark.parametrize("name", solvers.available())
@settings(SETTINGS, max_examples=25)
@given(case=step_problems())
def test_every_backend_on_realistic_problems(name, case):
    problem, relaxed = case
    ref = reference_of(problem)
    if relaxed:  # always feasible: the reference must find the optimum
        assert ref.status is Status.OPTIMAL
    check_backend(name, problem, relaxed, ref)


@pytest.mark.parametrize("name", solvers.available())
@settings(SETTINGS, max_examples=20)
@given(case=step_problems(degenerate=True))
def test_every_backend_on_degenerate_boxes(name, case):
    problem, relaxed = case
    ref = reference_of(problem)
    check_backend(name, problem, relaxed, ref)


def test_every_backend_with_lb_equal_ub_feasible():
    """lb == ub and b = J lb: the only feasible point; every backend that says optimal is on it."""
    rng = np.random.default_rng(7)
    J = KIN.jacobian(rng.uniform(-1.5, 1.5, 7), TRUE_LENGTHS)
    w = rng.uniform(-1.0, 1.0, 7)
    pr = step_problem(J, J @ w, w, w)
    ref = reference_of(pr)
    assert ref.status is Status.OPTIMAL
    np.testing.assert_allclose(ref.x, w, atol=1e-12)
    for name in solvers.available():
        check_backend(name, pr, False, ref)


QP_SOLVER_BACKENDS = [n for n in solvers.available() if solvers.backend_class(n).is_qp_solver]


@pytest.mark.parametrize("name", QP_SOLVER_BACKENDS)
@settings(SETTINGS, max_examples=15)
@given(joint=st.integers(0, 6), log_gap=st.floats(-15.0, 0.0), rows=st.sampled_from([3, 6]),
       theta=st.lists(st.floats(-1.9, 1.9), min_size=7, max_size=7))
def test_every_qp_backend_rejects_an_empty_box(name, joint, log_gap, rows, theta):
    """lb > ub on one joint by any gap 1e-15 … 1 is bad input (status error), never optimal.

    The fuzz found proxqp, qpsolvers:daqp, clarabel and piqp returning optimal for gaps up to
    6.3e-5; an empty box is not an infeasible QP to be solved to a tolerance.
    """
    J = KIN.jacobian(np.array(theta), TRUE_LENGTHS, rows=rows)
    lb, ub = -np.ones(7), np.ones(7)
    gap = 10.0 ** log_gap
    lb[joint], ub[joint] = 0.5 * gap, -0.5 * gap
    pr = step_problem(J, J @ np.zeros(7), lb, ub)
    sol = backend(name).solve(pr)
    assert sol.status is Status.ERROR and "lb > ub" in sol.info.get("error", ""), (name, sol.status, sol.info)
    assert np.all(sol.x == 0.0)
    # one contract at the solver boundary: the same message from every backend
    assert sol.info["error"] == check_step_problem(pr), (name, sol.info["error"])
