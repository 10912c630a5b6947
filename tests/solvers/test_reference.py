"""Tests of the ``reference`` backend (exact QP (3.10)) and the least-squares compromise."""

from __future__ import annotations

import copy

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from forceqp import solvers
from forceqp.bench import problems as testing
from forceqp.errors import SettingError
from forceqp.control.problem import StepProblemBuffer, step_problem
from forceqp.solvers import Status
from forceqp.solvers.reference import ReferenceBackend, kkt_certificate, least_squares_in_box
from forceqp.solvers.reference import least_squares
from forceqp.solvers.reference.householder import minnorm_lsq
from forceqp.solvers.reference.workspace import N_INT, make_workspace

KKT_TOL = 1e-10


def _feasible(seed: int, count: int) -> list:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        rows = 3 if k % 2 == 0 else 6
        out.append(testing.random_feasible_problem(rng, rows, active=bool((k // 2) % 2)))
    return out


@pytest.fixture(scope="module")
def feasible_problems() -> list:
    return _feasible(12345, 520)


@pytest.fixture(scope="module")
def infeasible_problems() -> list:
    rng = np.random.default_rng(777)
    return [testing.random_infeasible_problem(rng, 3 if k % 2 == 0 else 6) for k in range(100)]


def _clarabel(pr) -> np.ndarray:
    n = pr.P.shape[0]
    x = cp.Variable(n)
    cons = [pr.A @ x == pr.b, x >= pr.lb, x <= pr.ub]
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, pr.P) + pr.q @ x), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12,
               max_iter=200)
    assert prob.status == cp.OPTIMAL
    return np.asarray(x.value)


def test_registry_and_settings() -> None:
    be = solvers.make("reference", profile="high", max_iter=30)
    assert isinstance(be, ReferenceBackend) and be.is_qp_solver and be.name == "reference"
    with pytest.raises(SettingError, match="tol"):
        solvers.make("reference", bogus=1)


@pytest.mark.parametrize("warm", [False, True])
def test_certificate_on_feasible(feasible_problems, warm: bool) -> None:
    """Exact to ≤ 1e-10 (KKT), status optimal, cold and warm-started from unrelated steps."""
    be = ReferenceBackend()
    n_active = 0
    for pr in feasible_problems:
        if not warm:
            be.reset()
        sol = be.solve(pr)
        assert sol.status is Status.OPTIMAL, sol.info
        cert = kkt_certificate(pr, sol.x, sol.y, sol.z_box)
        assert cert["max"] <= KKT_TOL, cert
        assert sol.info["kkt"] <= KKT_TOL
        assert np.all(np.isfinite(sol.x)) and sol.x.shape == (7,)
        n_active += bool(np.any(sol.z_box != 0))
    assert n_active >= 100  # the set exercises active bounds


def test_matches_clarabel(feasible_problems) -> None:
    be = ReferenceBackend()
    worst = 0.0
    for pr in feasible_problems[:200]:
        sol = be.solve(pr)
        ref = _clarabel(pr)
        worst = max(worst, float(np.max(np.abs(sol.x - ref))))
    assert worst <= 1e-7, worst


def test_infeasible(infeasible_problems) -> None:
    be = ReferenceBackend()
    for pr in infeasible_problems:
        sol = be.solve(pr)
        assert sol.status is Status.INFEASIBLE
        assert sol.info["stage1_residual"] > 1e-6
        ls = least_squares_in_box(pr)
        assert ls.status is Status.OPTIMAL, ls.info
        np.testing.assert_allclose(sol.x, ls.x, atol=1e-12, rtol=0)
        # stage 1: same residual norm as an independent bounded least-squares solve
        ind = lsq_linear(pr.A, pr.b, bounds=(pr.lb, pr.ub), method="bvls", tol=1e-14)
        r_ours = np.linalg.norm(pr.A @ sol.x - pr.b)
        r_ind = np.linalg.norm(pr.A @ ind.x - pr.b)
        assert r_ours <= r_ind + 1e-8, (r_ours, r_ind)
        assert np.all(sol.x >= pr.lb) and np.all(sol.x <= pr.ub)
        # stage 2: the certificate of the QP with b replaced by A x₁, up to the rounding of
        # the (sometimes huge) multipliers of that degenerate problem
        pr2 = copy.copy(pr)
        pr2.b = pr.A @ sol.x
        cert = kkt_certificate(pr2, sol.x, sol.y, sol.z_box)
        assert cert["max"] <= 1e-10 + 1e-13 * ls.info["dual_scale"], cert


def test_stage2_picks_minimum_norm_among_compromises() -> None:
    """A = [1, 1] (one row, two columns), box [0, 1]², b = 5: every x on the top edge... only
    (1, 1) reaches A x = 2; with A = [1, 0] the compromise set is {1} × [−1, 1] → x₂ = 0."""
    pr = step_problem(np.array([[1.0, 0.0]]), np.array([5.0]), np.array([-1.0, -1.0]),
                      np.array([1.0, 1.0]))
    ls = least_squares_in_box(pr)
    assert ls.status is Status.OPTIMAL
    np.testing.assert_allclose(ls.x, [1.0, 0.0], atol=1e-14)
    sol = ReferenceBackend().solve(pr)
    assert sol.status is Status.INFEASIBLE
    np.testing.assert_allclose(sol.x, [1.0, 0.0], atol=1e-14)


def test_least_squares_on_feasible_is_the_qp_solution(feasible_problems) -> None:
    be = ReferenceBackend()
    for pr in feasible_problems[:50]:
        ls = least_squares_in_box(pr)
        sol = be.solve(pr)
        assert ls.status is Status.OPTIMAL
        assert ls.info["stage1_residual"] <= 1e-12
        np.testing.assert_allclose(ls.x, sol.x, atol=1e-9)


def test_relaxed(feasible_problems, infeasible_problems) -> None:
    be = ReferenceBackend()
    for pr in feasible_problems[:100] + infeasible_problems[:50]:
        n = pr.P.shape[0]
        rel = step_problem(pr.A, pr.b, pr.lb, pr.ub, relaxed=True)
        sol = be.solve(rel)
        assert sol.status is Status.OPTIMAL, sol.info
        cert = kkt_certificate(rel, sol.x, sol.y, sol.z_box)
        # slack multipliers y = 2ρδ reach ~1e7 on infeasible b: the rounding of the
        # stationarity terms (ε·|Aᵀy|) is then above 1e-10; allow exactly that floor
        floor = 64 * np.finfo(float).eps * float(np.max(np.abs(rel.A.T @ sol.y)))
        assert cert["max"] <= KKT_TOL + floor, cert
        assert sol.x.shape == (n + pr.A.shape[0],)
    ref = _clarabel(rel)
    np.testing.assert_allclose(sol.x, ref, atol=1e-6)


def _loop_sequence(rng, rows: int, steps: int):
    """Closed-loop-like: θ drifts and so does the task rate b = J ω₀ with ω₀ strictly inside
    the box (feasible with a Slater point); ω₀ has a large null-space part, so bounds are
    often active at the minimum-norm solution."""
    theta = testing.random_configuration(rng, margin=0.3)
    frac = 0.93 * np.sign(rng.uniform(-1.0, 1.0, 7))
    a = testing.TRUE_LENGTHS
    for _ in range(steps):
        theta = np.clip(theta + rng.normal(0, 2e-4, 7), -1.9, 1.9)
        frac = np.clip(frac + rng.normal(0, 0.01, 7), -0.95, 0.95)
        lb, ub = testing.random_box(rng, theta)
        w0 = 0.5 * (lb + ub) + 0.5 * frac * (ub - lb)
        J = testing._kin().jacobian(theta, a, rows=rows)
        yield J, J @ w0, lb, ub


@pytest.mark.parametrize("rows", [3, 6])
def test_warm_start_saves_iterations(rows: int) -> None:
    seq = list(_loop_sequence(np.random.default_rng(1), rows, 300))
    totals = {}
    for warm in (True, False):
        buf = StepProblemBuffer(rows)
        be = ReferenceBackend(warm_start=warm)
        total = 0
        for J, b, lb, ub in seq:
            pr = buf.update(J, b, lb, ub)  # the same Problem object, rewritten in place
            sol = be.solve(pr)
            total += sol.iterations
            if sol.status is Status.OPTIMAL:
                assert kkt_certificate(pr, sol.x, sol.y, sol.z_box)["max"] <= KKT_TOL
            else:
                assert sol.status is Status.INFEASIBLE and not testing.is_feasible(pr)
        totals[warm] = total
    assert totals[False] > 1.3 * len(seq)  # cold needs several Newton steps: bounds active
    assert totals[True] <= totals[False], totals
    assert totals[True] < 0.8 * totals[False], totals


def test_reset_forgets_warm_start(feasible_problems) -> None:
    be = ReferenceBackend()
    pr = feasible_problems[3]
    be.solve(feasible_problems[8])
    be.reset()
    fresh = ReferenceBackend().solve(pr)
    again = be.solve(pr)
    assert again.iterations == fresh.iterations
    np.testing.assert_array_equal(again.x, fresh.x)
    assert be.solve(pr).iterations == 0  # warm from its own solution


def test_rank_deficient_equal_rows() -> None:
    rng = np.random.default_rng(3)
    be = ReferenceBackend()
    for k in range(20):
        pr = testing.random_feasible_problem(rng, 3, active=bool(k % 2))
        A2 = np.vstack([pr.A, pr.A[1]])
        dup = step_problem(A2, np.append(pr.b, pr.b[1]), pr.lb, pr.ub)
        sol = be.solve(dup)
        assert sol.status is Status.OPTIMAL
        assert kkt_certificate(dup, sol.x, sol.y, sol.z_box)["max"] <= KKT_TOL
        np.testing.assert_allclose(sol.x, ReferenceBackend().solve(pr).x, atol=1e-9)
        # inconsistent duplicate: infeasible; the compromise is stage-1 optimal
        bad = step_problem(A2, np.append(pr.b, pr.b[1] + 1.0), pr.lb, pr.ub)
        sol = be.solve(bad)
        assert sol.status is Status.INFEASIBLE
        r = A2 @ sol.x - bad.b
        ind = lsq_linear(A2, bad.b, bounds=(pr.lb, pr.ub), method="bvls", tol=1e-14)
        assert np.linalg.norm(r) <= np.linalg.norm(A2 @ ind.x - bad.b) + 1e-8


def test_zero_width_box_entries() -> None:
    rng = np.random.default_rng(4)
    be = ReferenceBackend()
    for k in range(20):
        pr = testing.random_feasible_problem(rng, 3)
        w0 = np.linalg.lstsq(pr.A, pr.b, rcond=None)[0]
        lb, ub = pr.lb.copy(), pr.ub.copy()
        fix = [1, 4]
        w = np.clip(w0, lb, ub)
        lb[fix] = ub[fix] = w[fix]
        prz = step_problem(pr.A, pr.A @ np.clip(w, lb, ub), lb, ub)
        sol = be.solve(prz)
        assert sol.status is Status.OPTIMAL
        assert kkt_certificate(prz, sol.x, sol.y, sol.z_box)["max"] <= KKT_TOL
        assert np.all(sol.x[fix] == lb[fix])
        np.testing.assert_allclose(sol.x, _clarabel(prz), atol=1e-7)


def test_zero_matrix() -> None:
    lb = np.array([0.5, -1.0, -2.0])
    ub = np.array([1.0, 1.0, -0.5])
    pr = step_problem(np.zeros((3, 3)), np.zeros(3), lb, ub)
    sol = ReferenceBackend().solve(pr)
    assert sol.status is Status.OPTIMAL
    np.testing.assert_array_equal(sol.x, [0.5, 0.0, -0.5])
    assert kkt_certificate(pr, sol.x, sol.y, sol.z_box)["max"] <= KKT_TOL
    pr_bad = step_problem(np.zeros((3, 3)), np.ones(3), lb, ub)
    sol = ReferenceBackend().solve(pr_bad)
    assert sol.status is Status.INFEASIBLE
    np.testing.assert_array_equal(sol.x, [0.5, 0.0, -0.5])  # stage 2: min ‖x‖ over the box


def test_infinite_bounds_and_general_diagonal() -> None:
    rng = np.random.default_rng(9)
    for _ in range(20):
        pr = testing.random_feasible_problem(rng, 6, active=True)
        pr = copy.deepcopy(pr)
        pr.P = np.diag(rng.uniform(0.5, 5.0, 7))
        pr.q = rng.normal(size=7)
        pr.lb[[0, 3]] = -np.inf
        pr.ub[[3, 5]] = np.inf
        sol = ReferenceBackend().solve(pr)
        assert sol.status is Status.OPTIMAL
        assert kkt_certificate(pr, sol.x, sol.y, sol.z_box)["max"] <= KKT_TOL
        np.testing.assert_allclose(sol.x, _clarabel(pr), atol=1e-7)


def test_bad_input_returns_error() -> None:
    pr = testing.random_feasible_problem(np.random.default_rng(0), 6)
    be = ReferenceBackend()
    assert be.solve(pr).status is Status.OPTIMAL
    pr.b[2] = np.nan  # same arrays, rewritten in place
    sol = be.solve(pr)
    assert sol.status is Status.ERROR and np.all(sol.x == 0) and "finite" in sol.info["error"]
    pr.b[2] = 0.0
    pr.P[0, 1] = 1.0
    sol = be.solve(pr)
    assert sol.status is Status.ERROR and "diagonal" in sol.info["error"]
    pr.P[0, 1] = 0.0
    pr.lb[0], pr.ub[0] = 1.0, -1.0
    assert be.solve(pr).status is Status.ERROR
    assert least_squares_in_box(pr).status is Status.ERROR


def test_certificate_detects_violations() -> None:
    pr = step_problem(np.array([[1.0, 1.0]]), np.array([1.0]), np.array([0.0, 0.0]),
                      np.array([1.0, 1.0]))
    x, y, z = np.array([0.5, 0.5]), np.array([-1.0]), np.zeros(2)
    c = kkt_certificate(pr, x, y, z)
    assert c["max"] <= 1e-15
    c = kkt_certificate(pr, x, y, np.array([0.3, 0.0]))  # z on an interior coordinate
    assert c["complementarity"] == pytest.approx(0.15) and c["stationarity"] == pytest.approx(0.3)
    c = kkt_certificate(pr, np.array([1.2, 0.0]), y, z)
    assert c["primal_box"] == pytest.approx(0.2) and c["primal_eq"] == pytest.approx(0.2)
    pr.ub[1] = np.inf
    c = kkt_certificate(pr, x, y, np.array([0.0, 0.4]))
    assert c["dual_sign"] == pytest.approx(0.4)
    assert c["max"] == max(v for k, v in c.items() if k != "max")


# ---------------------------------------------------------------------------------------
# the allocation-free stage 1 (Householder QR least squares) and the closed-form stage 2


def _stage1(pr, pat=None):
    """Run the compiled stage 1 directly (cold, or warm from the working set ``pat``)."""
    m, n = pr.A.shape
    ws = make_workspace(m, n, max_iter=50, tol=1e-13, cert_tol=1e-10, feas_tol=1e-9,
                        check_tol=1e-4, warm_start=True)
    iw = np.zeros((N_INT, n), dtype=np.int64)
    x1 = np.empty(n)
    guess = pat is not None
    pat = np.zeros(n) if pat is None else np.asarray(pat, dtype=float).copy()
    it = least_squares.bvls(pr.A, pr.b, pr.lb, pr.ub, x1, 20 * n + 50, pat, guess, ws.vec, ws.mat, iw)
    return x1, it, pat


def _lsq_residual(A, b, lb, ub) -> float:
    ind = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-14)
    return float(np.linalg.norm(A @ ind.x - b))


def test_fast_stage1_matches_lsq_linear() -> None:
    """Stage 1 (QR-based BVLS), cold and warm-started from an unrelated working set, reaches
    the bounded least-squares minimum of scipy's lsq_linear to 1e-9 on 240 infeasible
    problems; the backend solving them in sequence (its stage 1 then starts from the previous
    problem's working set) returns the same residual, and the closed-form stage 2 serves most."""
    rng = np.random.default_rng(2024)
    be = ReferenceBackend()
    fast = 0
    prev_pat = None
    for k in range(240):
        pr = testing.random_infeasible_problem(rng, 3 if k % 2 else 6)
        r_ind = _lsq_residual(pr.A, pr.b, pr.lb, pr.ub)
        x1, it, pat = _stage1(pr)
        assert it >= 0
        assert np.all(x1 >= pr.lb) and np.all(x1 <= pr.ub)
        assert abs(np.linalg.norm(pr.A @ x1 - pr.b) - r_ind) <= 1e-9, (k, r_ind)
        if prev_pat is not None and prev_pat.shape == pat.shape:
            xw, itw, _ = _stage1(pr, prev_pat)
            assert itw >= 0
            assert abs(np.linalg.norm(pr.A @ xw - pr.b) - r_ind) <= 1e-9
        prev_pat = pat
        sol = be.solve(pr)
        assert sol.status is Status.INFEASIBLE
        assert abs(np.linalg.norm(pr.A @ sol.x - pr.b) - r_ind) <= 1e-9
        # the closed form of stage 2 applies when x₁ is the only stage-1 minimiser
        m, n = pr.A.shape
        d = np.full(n, 2.0)
        lam, xs, z = np.zeros(m), np.empty(n), np.empty(n)
        ws = make_workspace(m, n, max_iter=50, tol=1e-13, cert_tol=1e-10, feas_tol=1e-9,
                            check_tol=1e-4, warm_start=True)
        iw = np.zeros((N_INT, n), dtype=np.int64)
        if least_squares.stage2_closed_form(d, np.zeros(n), pr.A, pr.b, pr.lb, pr.ub, x1, lam, xs, z,
                                            ws.vec, ws.mat, iw):
            fast += 1
            np.testing.assert_allclose(xs, sol.x, atol=1e-9)
            pr2 = copy.copy(pr)
            pr2.b = pr.A @ xs
            assert kkt_certificate(pr2, xs, lam, z)["max"] <= 1e-10 + 1e-13 * (1 + np.abs(pr.A.T @ lam).max())
    assert fast >= 200, fast


def test_minnorm_least_squares_kernel() -> None:
    """The QR kernel gives numpy's minimum-norm least-squares solution, full rank or not."""
    rng = np.random.default_rng(5)
    for k in range(60):
        m, n = (6, 7) if k % 2 else (3, 7)
        A = rng.normal(size=(m, n))
        nf = int(rng.integers(1, n + 1))
        cols = rng.choice(n, nf, replace=False)
        if k % 3 == 0 and nf >= 2:
            A[:, cols[1]] = 2.5 * A[:, cols[0]]  # dependent free columns
        if k % 5 == 0:
            A[-1] = A[0]  # dependent rows
        r = rng.normal(size=m)
        p = np.empty(n)
        ws = make_workspace(m, n, max_iter=50, tol=1e-13, cert_tol=1e-10, feas_tol=1e-9,
                            check_tol=1e-4, warm_start=True)
        iw = np.zeros((N_INT, n), dtype=np.int64)
        idx = np.asarray(cols, dtype=np.int64)
        minnorm_lsq(A, idx, nf, r, p, ws.vec, ws.mat, iw)
        want = np.linalg.lstsq(A[:, cols], r, rcond=1e-12)[0]
        np.testing.assert_allclose(p[:nf], want, atol=1e-9 * (1 + np.abs(want).max()))


def test_fast_stage1_rank_deficient() -> None:
    """Rank-deficient A (duplicated and parallel columns, duplicated rows, a zero column):
    stage 1 reaches lsq_linear's minimum to 1e-9 and the backend returns a compromise in the
    box with that residual and a certified stage 2."""
    rng = np.random.default_rng(11)
    be = ReferenceBackend()
    for k in range(40):
        pr = testing.random_infeasible_problem(rng, 3 if k % 2 else 6)
        A = pr.A.copy()
        if k % 4 == 0:
            A[:, 5] = A[:, 2]            # equal columns
        elif k % 4 == 1:
            A[:, 6] = -0.5 * A[:, 0]     # parallel columns
        elif k % 4 == 2:
            A[-1] = A[0]                 # equal rows, inconsistent right-hand side
        else:
            A[:, 3] = 0.0                # zero column
        b = pr.b.copy()
        if k % 4 == 2:
            b[-1] = b[0] + 1.0
        bad = step_problem(A, b, pr.lb, pr.ub)
        r_ind = _lsq_residual(A, b, pr.lb, pr.ub)
        x1, it, _ = _stage1(bad)
        assert abs(np.linalg.norm(A @ x1 - b) - r_ind) <= 1e-9, (k, r_ind)
        for sol in (be.solve(bad), least_squares_in_box(bad)):
            assert np.all(sol.x >= pr.lb) and np.all(sol.x <= pr.ub)
            assert abs(np.linalg.norm(A @ sol.x - b) - r_ind) <= 1e-9, (k, r_ind)
            pr2 = copy.copy(bad)
            pr2.b = A @ sol.x
            scale = 1 + np.abs(A.T @ sol.y).max()
            assert kkt_certificate(pr2, sol.x, sol.y, sol.z_box)["max"] <= 1e-10 + 1e-13 * scale
        if k % 4 == 3:
            assert sol.x[3] == 0.0  # stage 2: a zero column takes its QP optimum
