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
from forceqp.control.problem import step_problem
from forceqp.solvers import Status
from forceqp.bench.problems import random_feasible_problem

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
    "P_offdiag": (lambda: _attr(P=lambda p: p.P + np.diag(np.full(6, 0.1), 1) + np.diag(np.full(6, 0.1), -1)), "P"),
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
    for kind in ("b_column", "lb_gt_ub_3e-9", "P_offdiag"):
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
