"""``pjmi`` and ``pjmi-clip`` on the general objective: min ½ωᵀWω + qᵀω s.t. Jω = b, W
symmetric positive definite (dense or diagonal), the box ignored (pjmi) or clipped to
afterwards (pjmi-clip).

Oracles: numpy's solve of the KKT system [[W, Jᵀ], [J, 0]] [ω; y] = [−q; b] (its least-squares
solution when J is rank-deficient: ω is still unique), and the closed form
ω = −W⁻¹q + W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹(b + JW⁻¹q). For P = 2I, q = 0 the answers are those of the code
before the general form (tests/data/diag_p_answers.npz, commit 23b2a3b), bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from forceqp import solvers
from forceqp.control.problem import step_problem
from forceqp.solvers import Status
from forceqp.bench.problems import random_feasible_problem

DATA = Path(__file__).resolve().parents[1] / "data" / "diag_p_answers.npz"


def _spd(rng: np.random.Generator, n: int, cond: float) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    M = (Q * np.geomspace(1.0, cond, n)) @ Q.T
    return np.triu(M) + np.triu(M, 1).T


def _kkt(W, q, J, b):
    """(ω, y) of Wω + q + Jᵀy = 0, Jω = b by numpy (lstsq: also for a rank-deficient J)."""
    n, m = W.shape[0], J.shape[0]
    K = np.block([[W, J.T], [J, np.zeros((m, m))]])
    sol = np.linalg.lstsq(K, np.r_[-q, b], rcond=None)[0]
    return sol[:n], sol[n:]


def _problem(rng, rows: int, dense: bool, cond: float = 1e3):
    pr = random_feasible_problem(rng, rows, active=True)
    pr.P = _spd(rng, 7, cond) * rng.uniform(0.5, 4.0) if dense else np.diag(rng.uniform(0.5, 8.0, 7))
    pr.q = rng.standard_normal(7) * rng.uniform(0.1, 5.0)
    return pr


@pytest.mark.parametrize("dense", [True, False])
def test_pjmi_is_the_equality_only_qp_optimum(dense):
    rng = np.random.default_rng(31 + dense)
    pj, pc = solvers.make("pjmi"), solvers.make("pjmi-clip")
    seen = set()
    for trial in range(60):
        pr = _problem(rng, (3, 6)[trial % 2], dense, cond=(1e2, 1e5)[trial % 3 == 0])
        w, y = _kkt(pr.P, pr.q, pr.A, pr.b)
        sol = pj.solve(pr)
        scale = 1.0 + np.max(np.abs(w))
        assert np.max(np.abs(sol.x - w)) <= 1e-9 * scale, trial
        # y: the KKT multipliers (unique for a full-rank J), stationarity to round-off
        assert np.max(np.abs(sol.y - y)) <= 1e-7 * (1.0 + np.max(np.abs(y))), trial
        assert np.max(np.abs(pr.P @ sol.x + pr.q + pr.A.T @ sol.y)) <= 1e-8 * (1.0 + np.max(np.abs(pr.A.T @ y)))
        box = max(0.0, np.max(pr.lb - sol.x), np.max(sol.x - pr.ub))
        eq = np.max(np.abs(pr.A @ sol.x - pr.b))
        assert (sol.status is Status.OPTIMAL) == bool(max(box, eq) <= pj.check_tol)
        clipped = pc.solve(pr)
        assert np.max(np.abs(clipped.x - np.clip(w, pr.lb, pr.ub))) <= 1e-9 * scale
        assert clipped.y is None
        assert (clipped.status is Status.OPTIMAL) == (clipped.info["eq_residual"] <= pc.check_tol)
        seen.add((sol.status, clipped.status))
    assert (Status.INACCURATE, Status.INACCURATE) in seen  # the box is violated and clipping breaks Jω = b


def test_pjmi_matches_the_closed_form():
    """ω = −W⁻¹q + W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹(b + JW⁻¹q), y = −(JW⁻¹Jᵀ)⁻¹(b + JW⁻¹q), written out."""
    rng = np.random.default_rng(5)
    for rows in (3, 6):
        pr = _problem(rng, rows, dense=True)
        Wi = np.linalg.inv(pr.P)
        S = pr.A @ Wi @ pr.A.T
        t = np.linalg.solve(S, pr.b + pr.A @ Wi @ pr.q)
        w = -Wi @ pr.q + Wi @ pr.A.T @ t
        sol = solvers.make("pjmi").solve(pr)
        assert np.max(np.abs(sol.x - w)) <= 1e-9 * (1.0 + np.max(np.abs(w)))
        assert np.max(np.abs(sol.y + t)) <= 1e-7 * (1.0 + np.max(np.abs(t)))


def test_pjmi_dense_rank_deficient_and_relaxed():
    """Two equal rows of J (b consistent): ω is still the KKT optimum; the relaxed form with a
    dense block, W = diag(M, 2ρI), A = [J, −I]: the KKT optimum too; no rows: ω = −W⁻¹q."""
    rng = np.random.default_rng(8)
    pr = _problem(rng, 6, dense=True)
    pr.A[1] = pr.A[0]
    pr.b[1] = pr.b[0]
    w, _ = _kkt(pr.P, pr.q, pr.A, pr.b)
    sol = solvers.make("pjmi").solve(pr)
    assert np.max(np.abs(sol.x - w)) <= 1e-8 * (1.0 + np.max(np.abs(w)))
    assert sol.info["eq_residual"] <= 1e-10

    base = _problem(rng, 6, dense=True)
    rp = step_problem(base.A, base.b, base.lb, base.ub, relaxed=True, rho=10.0)
    rp.P[:7, :7] = base.P
    rp.q[:7] = base.q
    w, _ = _kkt(rp.P, rp.q, rp.A, rp.b)
    sol = solvers.make("pjmi").solve(rp)
    assert np.max(np.abs(sol.x - w)) <= 1e-9 * (1.0 + np.max(np.abs(w)))

    none = qpsolvers.Problem(base.P, base.q, None, None, np.zeros((0, 7)), np.zeros(0), base.lb, base.ub)
    sol = solvers.make("pjmi").solve(none)
    assert np.max(np.abs(sol.x + np.linalg.solve(base.P, base.q))) <= 1e-10 * (1.0 + np.max(np.abs(sol.x)))


@pytest.mark.parametrize("profile", ["default", "high"])
@pytest.mark.parametrize("name", ["pjmi", "pjmi-clip"])
def test_P_2I_q_0_answers_unchanged(name, profile):
    d = np.load(DATA)
    backend = solvers.make(name, profile=profile)
    x_old = d[f"{name}|{profile}|x"]
    status_old = d[f"{name}|{profile}|status"]
    k = 0
    while f"A{k}" in d.files:
        pr = step_problem(d[f"A{k}"], d[f"b{k}"], d[f"lb{k}"], d[f"ub{k}"], relaxed=bool(d[f"relaxed{k}"]))
        sol = backend.solve(pr)
        x = np.pad(sol.x, (0, 13 - sol.x.size), constant_values=np.nan)
        assert np.array_equal(x, x_old[k], equal_nan=True), (k, np.nanmax(np.abs(x - x_old[k])))
        assert str(sol.status) == status_old[k]
        k += 1
    assert k == 24
