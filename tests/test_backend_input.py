"""Input at the solver boundary of the QP-solver backends (osqp, proxqp, clarabel, qpsolvers:*).

Every one of them checks the step problem with the one check (forceqp.solvers.check) before any
solver call and answers a rejected problem with status ``error``, ``info["error"]`` the reason
and x = 0 — never ``optimal``, never an exception. The bad inputs are those a fuzz of the
backends found accepted as ``optimal`` (issue 10; /work/shared/cases/README.md): A = None with
b given, a 1-D A, a column-vector b, lb > ub by a tolerance-sized gap (proxqp accepted up to
6.3e-5, qpsolvers:daqp 7e-7, clarabel and piqp 3e-9), plus NaN data, a bad P and G rows.

Settings: every backend raises SettingError on an unknown setting, qpsolvers:<each installed
solver> included, and every setting forceqp lists for a qpsolvers solver is one its native
solver knows (checked against the native library, not against forceqp's own list).
"""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from forceqp import solvers
from forceqp.errors import SettingError
from forceqp.problem import step_problem
from forceqp.solvers import Status
from forceqp.testing import random_feasible_problem

NATIVE = ["osqp", "proxqp", "clarabel"]
#: The installed qpsolvers solvers, spelled out (a missing one must fail, not vanish).
QPSOLVERS = ["clarabel", "daqp", "highs", "osqp", "piqp", "proxqp", "quadprog", "scs"]
MINE = NATIVE + ["qpsolvers:" + s for s in QPSOLVERS]


def test_the_installed_qpsolvers_solvers_are_the_listed_ones():
    assert sorted(qpsolvers.available_solvers) == QPSOLVERS


def _good(seed: int = 3):
    return random_feasible_problem(np.random.default_rng(seed), 6)


def _gap(size: float):
    """A box with lb > ub by ``size`` on joint 2 (otherwise the good problem)."""
    pr = _good()
    mid = 0.5 * (pr.lb[2] + pr.ub[2])
    pr.lb[2], pr.ub[2] = mid + 0.5 * size, mid - 0.5 * size
    return pr


def _attr(**changes):
    """The good problem with attributes rewritten after construction (qpsolvers.Problem's own
    constructor would reshape a 1-D A or a column b into valid arrays)."""
    pr = _good()
    for k, v in changes.items():
        setattr(pr, k, v(pr) if callable(v) else v)
    return pr


def _nan(name, i=0):
    def f(pr):
        v = getattr(pr, name).copy()
        v.flat[i] = np.nan
        return v
    return f


def _spd(seed: int = 0, n: int = 7, cond: float = 1e3) -> np.ndarray:
    """A dense symmetric positive-definite n × n matrix with eigenvalues log-spaced in [1, cond]
    (exactly symmetric: the upper triangle mirrored)."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    M = (Q * np.geomspace(1.0, cond, n)) @ Q.T
    return np.triu(M) + np.triu(M, 1).T


def _nonsym(rel: float) -> np.ndarray:
    """A dense SPD P with one pair P_03 ≠ P_30 by ``rel``·√(P_00 P_33)."""
    P = _spd(1)
    P[0, 3] += rel * np.sqrt(P[0, 0] * P[3, 3])
    return P


def _indefinite() -> np.ndarray:
    """Symmetric, positive diagonal, one negative eigenvalue (−1): Q diag(−1, 1, 2, …) Qᵀ + a
    diagonal large enough that the diagonal alone looks fine."""
    rng = np.random.default_rng(2)
    Q, _ = np.linalg.qr(rng.standard_normal((7, 7)))
    M = (Q * np.r_[-1.0, np.arange(1.0, 7.0)]) @ Q.T
    M = np.triu(M) + np.triu(M, 1).T
    assert np.all(np.diag(M) > 0) and np.linalg.eigvalsh(M)[0] < -0.9
    return M


def _semidefinite() -> np.ndarray:
    """B Bᵀ with B of rank 6 (7 × 6): symmetric, positive diagonal, one eigenvalue 0."""
    B = np.random.default_rng(3).standard_normal((7, 6))
    M = B @ B.T
    M = np.triu(M) + np.triu(M, 1).T
    assert np.all(np.diag(M) > 0) and abs(np.linalg.eigvalsh(M)[0]) < 1e-12 * np.abs(M).max()
    return M


def _sym_with(P: np.ndarray, i: int, j: int, v: float) -> np.ndarray:
    P = P.copy()
    P[i, j] = P[j, i] = v
    return P


#: bad input → a word the error message must contain (written from the contract, not the code)
BAD = {
    "A_none": (lambda: _attr(A=None), "A"),
    "A_1d": (lambda: _attr(A=lambda p: p.A[0].copy(), b=lambda p: p.b[:1].copy()), "A"),
    "b_column": (lambda: _attr(b=lambda p: p.b.reshape(-1, 1).copy()), "b"),
    "b_short": (lambda: _attr(b=lambda p: p.b[:-1].copy()), "b"),
    "lb_gt_ub_6.3e-5": (lambda: _gap(6.3e-5), "lb > ub"),
    "lb_gt_ub_7e-7": (lambda: _gap(7e-7), "lb > ub"),
    "lb_gt_ub_3e-9": (lambda: _gap(3e-9), "lb > ub"),
    "lb_gt_ub_1e-15": (lambda: _gap(1e-15), "lb > ub"),
    "lb_plus_inf": (lambda: _attr(lb=lambda p: np.where(np.arange(p.lb.size) == 3, np.inf, p.lb),
                                  ub=lambda p: np.where(np.arange(p.ub.size) == 3, np.inf, p.ub)),
                    "box is empty"),
    "ub_minus_inf": (lambda: _attr(lb=lambda p: np.where(np.arange(p.lb.size) == 1, -np.inf, p.lb),
                                   ub=lambda p: np.where(np.arange(p.ub.size) == 1, -np.inf, p.ub)),
                     "box is empty"),
    "A_nan": (lambda: _attr(A=_nan("A", 5)), "A"),
    "b_inf": (lambda: _attr(b=lambda p: np.where(np.arange(p.b.size) == 1, np.inf, p.b)), "b"),
    "q_nan": (lambda: _attr(q=_nan("q", 2)), "q"),
    "lb_nan": (lambda: _attr(lb=_nan("lb", 4)), "NaN"),
    "P_zero_diag": (lambda: _attr(P=lambda p: np.diag(np.r_[0.0, np.full(6, 2.0)])), "P"),
    "P_nonsym": (lambda: _attr(P=lambda p: p.P + np.diag(np.full(6, 0.1), 1)), "P"),
    "P_nonsym_1e-9": (lambda: _attr(P=lambda p: _nonsym(1e-9)), "P"),
    "P_indefinite": (lambda: _attr(P=lambda p: _indefinite()), "P"),
    "P_semidefinite": (lambda: _attr(P=lambda p: _semidefinite()), "P"),
    "P_nan_offdiag": (lambda: _attr(P=_nan("P", 1)), "P"),
    "P_inf_offdiag": (lambda: _attr(P=lambda p: _sym_with(p.P, 2, 5, np.inf)), "P"),
    "P_int": (lambda: _attr(P=lambda p: (2 * np.eye(7)).astype(int)), "P"),
    "lb_list": (lambda: _attr(lb=lambda p: list(p.lb)), "lb"),
    "G_rows": (lambda: _attr(G=np.eye(7), h=np.ones(7)), "G"),
}


@pytest.mark.parametrize("kind", sorted(BAD))
@pytest.mark.parametrize("name", MINE)
def test_bad_input_is_an_error_never_optimal(name, kind):
    make_bad, word = BAD[kind]
    backend = solvers.make(name)
    sol = backend.solve(make_bad())
    assert sol.status is Status.ERROR, (name, kind, sol.status, sol.info)
    assert word in sol.info["error"], (name, kind, sol.info["error"])
    assert np.all(sol.x == 0.0)
    # the good problem is solved by the same object afterwards (the reject left no state behind)
    good = _good()
    after = backend.solve(good)
    assert after.status in (Status.OPTIMAL, Status.INACCURATE)  # OSQP default: its trap
    assert np.all(np.isfinite(after.x))


@pytest.mark.parametrize("name", MINE)
def test_every_backend_rejects_with_the_same_message(name):
    """One contract: the same bad problem gets the same error text from every QP backend."""
    msgs = {}
    for kind in ("b_column", "lb_gt_ub_3e-9", "P_nonsym", "P_indefinite"):
        msgs[kind] = solvers.make(name).solve(BAD[kind][0]()).info["error"]
    ref = {kind: solvers.make("osqp").solve(BAD[kind][0]()).info["error"] for kind in msgs}
    assert msgs == ref


def test_a_gap_of_zero_is_a_valid_box():
    """lb == ub is a fixed joint, not bad input (the boundary of the lb > ub check)."""
    pr = _good()
    pr.lb[2] = pr.ub[2] = 0.0
    for name in MINE:
        assert solvers.make(name, profile="high").solve(pr).status is not Status.ERROR, name


@pytest.mark.parametrize("name", MINE + ["reference", "rnn", "rnn-converged", "pjmi", "pjmi-clip"])
def test_unknown_setting_raises(name):
    with pytest.raises(SettingError):
        solvers.make(name, not_a_setting=1)


@pytest.mark.parametrize("solver", QPSOLVERS)
def test_bad_setting_value_raises(solver):
    from forceqp.solvers.qpsolvers_ import SOLVER_SETTINGS

    typed = [k for k, v in SOLVER_SETTINGS[solver].items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if typed:  # quadprog has a boolean setting only
        with pytest.raises(SettingError):
            solvers.make(f"qpsolvers:{solver}", **{typed[0]: "not a number"})


def _native_knows(solver: str, key: str) -> bool:
    """Does the native library behind qpsolvers' ``solver`` know the option ``key``?

    For the solvers whose qpsolvers wrapper silently drops an unknown option (piqp, clarabel
    via setattr; highs via setOptionValue), ask the native settings object; for the others an
    unknown keyword raises inside the solve, checked by solving with the option set.
    """
    if solver == "piqp":
        import piqp

        return hasattr(piqp.DenseSolver().settings, key)
    if solver == "clarabel":
        import clarabel

        return hasattr(clarabel.DefaultSettings(), key)
    if solver == "highs":
        import highspy

        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        return h.getOptionValue(key)[0] == highspy.HighsStatus.kOk
    return True  # checked by the solve in the test


@pytest.mark.parametrize("solver", QPSOLVERS)
def test_listed_settings_are_native_options(solver):
    from forceqp.solvers.qpsolvers_ import SOLVER_SETTINGS

    listed = SOLVER_SETTINGS[solver]
    assert all(_native_knows(solver, k) for k in listed), [k for k in listed if not _native_knows(solver, k)]
    # every listed option, at its listed default, is accepted by the native solve
    pr = _good()
    sol = solvers.make(f"qpsolvers:{solver}", **listed).solve(pr)
    assert sol.status in (Status.OPTIMAL, Status.INACCURATE), (solver, sol.info)


def test_an_unlisted_qpsolvers_solver_accepts_no_settings(monkeypatch):
    """A solver qpsolvers has but forceqp has no option list for: settings are refused."""
    from forceqp.solvers import qpsolvers_

    monkeypatch.delitem(qpsolvers_.SOLVER_SETTINGS, "scs")
    with pytest.raises(SettingError, match="no option list"):
        solvers.make("qpsolvers:scs", eps_abs=1e-6)
    assert solvers.make("qpsolvers:scs").kwargs == {}


def test_relaxed_problem_with_infinite_bounds_is_valid():
    pr = _good()
    rp = step_problem(pr.A, pr.b, pr.lb, pr.ub, relaxed=True)
    for name in MINE:
        assert solvers.make(name, profile="high").solve(rp).status is not Status.ERROR, name


#: every backend, the chapter's methods and the reference included
EVERY = MINE + ["reference", "rnn", "rnn-converged", "pjmi", "pjmi-clip"]
P_DEFECTS = ("P_zero_diag", "P_nonsym", "P_nonsym_1e-9", "P_indefinite", "P_semidefinite",
             "P_nan_offdiag", "P_inf_offdiag")


@pytest.mark.parametrize("name", EVERY)
def test_a_bad_P_is_the_same_error_from_every_backend(name):
    """A non-symmetric, indefinite, semidefinite or non-finite P: status ``error``, x = 0 and
    one message, word for word the same from every backend."""
    from forceqp.solvers.check import VALUE_MESSAGES

    backend = solvers.make(name)
    for kind in P_DEFECTS:
        sol = backend.solve(BAD[kind][0]())
        assert sol.status is Status.ERROR, (name, kind, sol.status)
        assert sol.info["error"] == VALUE_MESSAGES[1], (name, kind, sol.info["error"])
        assert np.all(sol.x == 0.0)


def _dense(seed: int = 3, cond: float = 1e3, rel_asym: float = 0.0):
    """The good problem with a dense SPD P (optionally non-symmetric by ``rel_asym``, within the
    contract's tolerance) and a linear term q."""
    pr = _good(seed)
    pr.P = _spd(seed, cond=cond)
    pr.P[1, 4] += rel_asym * np.sqrt(pr.P[1, 1] * pr.P[4, 4])
    pr.q = np.random.default_rng(seed).standard_normal(7)
    return pr


@pytest.mark.parametrize("name", MINE)
def test_a_dense_spd_P_and_a_linear_term_are_accepted(name):
    """Dense SPD P (condition 1e3, and 1e6 with a 1e-13 asymmetry) and q ≠ 0 are valid input:
    no ``error`` from any QP backend."""
    for pr in (_dense(3), _dense(4, cond=1e6, rel_asym=1e-13)):
        sol = solvers.make(name, profile="high").solve(pr)
        assert sol.status is not Status.ERROR, (name, sol.info)
        assert np.all(np.isfinite(sol.x))


def test_the_P_check_agrees_with_eigenvalues():
    """check_step_problem's P rule against numpy's eigenvalues (the oracle) on random symmetric
    matrices whose smallest Jacobi-scaled eigenvalue is clearly positive (≥ 1e-6) or clearly
    negative (≤ −1e-6), dense and diagonal, plus its two fixed boundaries."""
    from forceqp.solvers.check import PD_RTOL, VALUE_MESSAGES, check_step_problem

    rng = np.random.default_rng(7)
    seen = {True: 0, False: 0}
    for trial in range(400):
        n = int(rng.integers(1, 14))
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        eig = rng.uniform(-0.3, 3.0, n) * 10.0 ** rng.uniform(-3, 3, n)
        M = (Q * eig) @ Q.T if trial % 5 else np.diag(np.abs(eig) * rng.choice([-1.0, 1.0, 1.0, 1.0], n))
        M = np.triu(M) + np.triu(M, 1).T
        d = np.diag(M)
        if np.any(d <= 0):
            spd = False
        else:
            s = 1.0 / np.sqrt(d)
            lo = np.linalg.eigvalsh(M * s[:, None] * s[None, :])[0]
            if abs(lo) < 1e-6:
                continue
            spd = lo > 0
        pr = qpsolvers.Problem(M, np.zeros(n), None, None, np.zeros((0, n)), np.zeros(0),
                               np.full(n, -1.0), np.full(n, 1.0))
        assert (check_step_problem(pr) is None) == spd, (trial, n, eig)
        if not spd:
            assert check_step_problem(pr) == VALUE_MESSAGES[1]
        seen[spd] += 1
    assert min(seen.values()) > 50, seen

    def check(P):
        n = P.shape[0]
        return check_step_problem(qpsolvers.Problem(P, np.zeros(n), None, None, np.zeros((0, n)),
                                                    np.zeros(0), -np.ones(n), np.ones(n)))

    # the pivot floor: [[1, c], [c, 1]] has the one relative pivot 1 − c²
    for gap, ok in ((10 * PD_RTOL, True), (0.1 * PD_RTOL, False)):
        c = np.sqrt(1.0 - gap)
        assert (check(np.array([[1.0, c], [c, 1.0]])) is None) is ok, gap
    # the symmetry tolerance, relative to √(P_ii P_jj) (scale-free: P scaled by 1e8)
    for rel, ok in ((0.5e-12, True), (2e-12, False)):
        P = _spd(5) * 1e8
        P[2, 6] += rel * np.sqrt(P[2, 2] * P[6, 6])
        assert (check(P) is None) is ok, rel
