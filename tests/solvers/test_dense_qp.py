"""The general step problem on the QP-solver backends: dense symmetric positive-definite P and
a linear term q (issue 20), ``min ½ xᵀPx + qᵀx  s.t.  A x = b,  lb ≤ x ≤ ub``.

Oracle: DAQP called through qpsolvers directly (not through forceqp), at primal_tol 1e-9, its
answer checked against the KKT conditions in numpy (stationarity of the active-set system,
multiplier signs) before it is used.

- random dense SPD problems (condition 1e2 and 1e4, 3 and 6 rows, with active bounds): every
  backend's ``optimal`` answer is the oracle's to 1e-6 (``high`` profile), and most answers are
  ``optimal``;
- warm sequences in one rewritten buffer where P and q change on every call (and P switches
  between diagonal and dense): every ``optimal`` answer is the oracle's of *that* step — a
  backend that kept the previous P or q would be wrong by far more than the tolerance;
- P = 2I, q = 0 (the chapter's problem): the answers are those the code gave before dense P
  was supported, stored in tests/data/diag_p_answers.npz (written by
  tests/data/make_diag_p_answers.py at commit 23b2a3b): bit for bit, ProxQP to 1e-9 (its
  answers vary from run to run in the last digits, before and after).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from forceqp import solvers
from forceqp.control.problem import StepProblemBuffer, step_problem
from forceqp.robots import IiwaKinematics
from forceqp.solvers import Status
from forceqp.bench.problems import TRUE_LENGTHS, random_box, random_configuration, random_feasible_problem

NATIVE = ["osqp", "proxqp", "clarabel"]
VIA_QPSOLVERS = ["qpsolvers:" + s for s in ("clarabel", "daqp", "highs", "osqp", "piqp", "proxqp",
                                            "quadprog", "scs")]
ALL = NATIVE + VIA_QPSOLVERS
#: share of ``optimal`` answers required: OSQP and ProxQP give up on a few (iteration_limit,
#: inaccurate); quadprog's "constraints are inconsistent" on degenerate 6-row vertices
#: (test_qp_backends.py) and SCS's iteration cap at 1e-9 on condition-1e4 P cost more
MIN_OPTIMAL = {name: 0.95 for name in ALL} | {"qpsolvers:quadprog": 0.85, "qpsolvers:scs": 0.8}
DATA = Path(__file__).resolve().parents[1] / "data" / "diag_p_answers.npz"


def _spd(rng: np.random.Generator, n: int, cond: float) -> np.ndarray:
    """Dense SPD, eigenvalues log-spaced in [1, cond] in a random basis, exactly symmetric."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    M = (Q * np.geomspace(1.0, cond, n)) @ Q.T
    return np.triu(M) + np.triu(M, 1).T


def _kkt_ok(pr, x: np.ndarray, tol: float = 1e-7) -> bool:
    """x is the QP's optimum by its KKT conditions: feasible, and Px + q + Aᵀy + z = 0 for some
    y and z with z_i ≥ 0 where x_i = ub_i, z_i ≤ 0 where x_i = lb_i (any sign where lb_i = ub_i),
    z_i = 0 elsewhere — found by scipy's bounded least squares (lsq_linear), so a dependent
    active set (more active rows than unknowns) is judged right."""
    from scipy.optimize import lsq_linear

    n = x.size
    scale = 1.0 + np.max(np.abs(x))
    if np.max(np.abs(pr.A @ x - pr.b)) > tol * scale or np.any(x < pr.lb - tol) or np.any(x > pr.ub + tol):
        return False
    up = np.isclose(x, pr.ub, rtol=0, atol=1e-8)
    lo = np.isclose(x, pr.lb, rtol=0, atol=1e-8)
    act = np.flatnonzero(up | lo)
    m = pr.A.shape[0]
    G = np.vstack([pr.A, np.eye(n)[act]])  # y for the rows, z for the active bounds
    g = -(pr.P @ x + pr.q)
    low = np.r_[np.full(m, -np.inf), np.where(up[act], 0.0, -np.inf)]
    high = np.r_[np.full(m, np.inf), np.where(lo[act], 0.0, np.inf)]
    low[m:][up[act] & lo[act]], high[m:][up[act] & lo[act]] = -np.inf, np.inf
    res = lsq_linear(G.T, g, bounds=(low, high), method="bvls", tol=1e-14)
    size = max(np.max(np.abs(g)), np.max(np.abs(G)) * np.max(np.abs(res.x), initial=0.0), 1.0)
    return float(np.max(np.abs(G.T @ res.x - g))) <= 1e-8 * size


def _oracle(pr) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = qpsolvers.solve_problem(pr, solver="daqp", primal_tol=1e-9)
    assert sol.found and _kkt_ok(pr, sol.x)
    return sol.x.copy()


def _dense_problem(rng: np.random.Generator, rows: int, cond: float):
    pr = random_feasible_problem(rng, rows, active=True)
    pr.P = _spd(rng, 7, cond) * rng.uniform(0.5, 4.0)
    pr.q = rng.standard_normal(7) * rng.uniform(0.1, 5.0)
    return pr


@pytest.fixture(scope="module")
def dense_set():
    rng = np.random.default_rng(20261218)
    probs = [_dense_problem(rng, rows, cond) for _ in range(30) for rows in (3, 6) for cond in (1e2, 1e4)]
    return probs, [_oracle(pr) for pr in probs]


def test_the_dense_problems_have_active_bounds(dense_set):
    """The set is not trivial: most optima sit on a bound, and q moves them (q = 0 differs)."""
    probs, xs = dense_set
    on_bound = [np.any(np.isclose(x, pr.lb, atol=1e-8) | np.isclose(x, pr.ub, atol=1e-8))
                for pr, x in zip(probs, xs)]
    assert np.mean(on_bound) > 0.5
    pr = probs[0]
    no_q = qpsolvers.Problem(pr.P, np.zeros(7), None, None, pr.A, pr.b, pr.lb, pr.ub)
    assert np.max(np.abs(_oracle(no_q) - xs[0])) > 1e-3


@pytest.mark.parametrize("name", ALL)
def test_dense_P_and_q_agree_with_daqp(name, dense_set):
    probs, xs = dense_set
    backend = solvers.make(name, profile="high")
    optimal, wrong = 0, []
    for i, (pr, xo) in enumerate(zip(probs, xs)):
        sol = backend.solve(pr)  # one persistent backend across unrelated problems
        assert sol.status is not Status.ERROR or name == "qpsolvers:quadprog", (i, sol.info)
        assert np.all(np.isfinite(sol.x))
        if sol.status is Status.OPTIMAL:
            optimal += 1
            err = float(np.max(np.abs(sol.x - xo)))
            if err > 1e-6:
                wrong.append((i, err))
    assert not wrong, f"{name}: optimal but not the optimum: {wrong[:5]}"
    assert optimal >= MIN_OPTIMAL[name] * len(probs), f"{name}: {optimal}/{len(probs)} optimal"


def _changing_sequence(seed: int, steps: int, rows: int, switch: bool):
    """A closed-loop-like sequence in ONE buffer rewritten in place, where P and q change on
    every call: P_k = 2I + c_k J_kᵀJ_k (c_k = 1 + 0.8 sin 0.5k, J_k the iiwa's 6-row
    Jacobian at a drifting θ: dense, SPD, 10 % and more apart from step to step), q_k smooth
    and O(1). With ``switch``, steps 0–4 and 30–34 have P = 2I, q = 0 (diagonal ↔ dense)."""
    rng = np.random.default_rng(seed)
    kin = IiwaKinematics()
    theta = random_configuration(rng, margin=0.4)
    drift = rng.uniform(-1.0, 1.0, 7)
    phase = rng.uniform(0, 2 * np.pi, 7)
    base = rng.uniform(-0.5, 0.5, 7)
    idx = rng.choice(7, size=2, replace=False)
    base[idx] = np.sign(rng.uniform(-1, 1, 2)) * 2.6  # two joints ask beyond their bound
    buf = StepProblemBuffer(rows)
    pr = buf.problem
    for k in range(steps):
        theta = theta + 2e-3 * drift
        lb, ub = random_box(rng, theta)
        J = kin.jacobian(theta, TRUE_LENGTHS, rows=rows)
        w0 = np.clip(base + 0.1 * np.sin(0.05 * k + phase), lb, ub)
        buf.update(J, J @ w0, lb, ub)
        if switch and (k < 5 or 30 <= k < 35):
            pr.P[:] = 2.0 * np.eye(7)
            pr.q[:] = 0.0
        else:
            J6 = kin.jacobian(theta, TRUE_LENGTHS, rows=6)
            M = 2.0 * np.eye(7) + (1.0 + 0.8 * np.sin(0.5 * k)) * (J6.T @ J6)
            pr.P[:] = np.triu(M) + np.triu(M, 1).T
            pr.q[:] = 0.5 * np.sin(0.2 * k + phase)
        yield pr


@pytest.mark.parametrize("name", ALL)
def test_warm_sequence_with_P_and_q_changing_every_call(name):
    backend = solvers.make(name, profile="high")
    optimal = total = 0
    for seed, rows, switch in ((1, 6, False), (2, 3, True)):
        backend.reset()
        moved = 0.0
        prev = None
        for k, pr in enumerate(_changing_sequence(seed, 60, rows, switch)):
            xo = _oracle(pr)
            if prev is not None:  # the optimum moves: keeping an old P or q would show
                moved = max(moved, float(np.max(np.abs(xo - prev))))
            prev = xo
            sol = backend.solve(pr)
            total += 1
            assert np.all(np.isfinite(sol.x))
            if sol.status is Status.OPTIMAL:
                optimal += 1
                assert np.max(np.abs(sol.x - xo)) <= 1e-6, (name, seed, k, np.max(np.abs(sol.x - xo)))
        assert moved > 1e-2
    assert optimal >= MIN_OPTIMAL[name] * total, f"{name}: {optimal}/{total} optimal"


@pytest.mark.parametrize("name", NATIVE)
def test_native_backends_update_rather_than_rebuild_on_dense_P(name):
    """On the changing sequence a native backend is set up once for the dense P (osqp and
    clarabel once more for the diagonal → dense switch), not per step."""
    backend = solvers.make(name, profile="high", **({"retry_cold": False} if name == "proxqp" else {}))
    rebuilt = []
    for k, pr in enumerate(_changing_sequence(2, 60, 3, True)):
        sol = backend.solve(pr)
        if sol.info.get("rebuilt"):
            rebuilt.append(k)
    if name == "proxqp":  # dense H is updated in place; re-init only after an unsound answer
        assert rebuilt[0] == 0 and len(rebuilt) <= 3, rebuilt
    else:
        assert rebuilt == [0, 5], rebuilt


def _stored():
    d = np.load(DATA)
    probs = []
    k = 0
    while f"A{k}" in d.files:
        probs.append(step_problem(d[f"A{k}"], d[f"b{k}"], d[f"lb{k}"], d[f"ub{k}"],
                                  relaxed=bool(d[f"relaxed{k}"])))
        k += 1
    return d, probs


STORED = ["osqp", "proxqp", "clarabel"] + ["qpsolvers:" + s for s in
                                           ("clarabel", "daqp", "highs", "osqp", "piqp", "proxqp", "quadprog")]


@pytest.mark.parametrize("profile", ["default", "high"])
@pytest.mark.parametrize("name", STORED)
def test_P_2I_q_0_answers_unchanged(name, profile):
    d, probs = _stored()
    assert len(probs) == 24
    backend = solvers.make(name, profile=profile)
    x_old = d[f"{name}|{profile}|x"]
    status_old = d[f"{name}|{profile}|status"]
    iters_old = d[f"{name}|{profile}|iterations"]
    for k, pr in enumerate(probs):
        sol = backend.solve(pr)
        x = np.pad(sol.x, (0, 13 - sol.x.size), constant_values=np.nan)
        assert str(sol.status) == status_old[k], (k, sol.status, status_old[k])
        if "proxqp" in name:
            assert np.allclose(x, x_old[k], rtol=0, atol=1e-9, equal_nan=True), k
        else:
            assert np.array_equal(x, x_old[k], equal_nan=True), (k, np.nanmax(np.abs(x - x_old[k])))
            assert sol.iterations == iters_old[k], k
