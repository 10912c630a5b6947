"""Regression tests of the QP-solver backends on the step QPs that trapped them in a fuzz.

Data: /work/shared/cases/step_qp_traps.npz (README there), copied to
tests/data/step_qp_traps.npz; P = 2I, q = 0. The oracle is independent of forceqp's solvers:
r* = min over the box of ‖A x − b‖∞ by an LP (scipy HiGHS) and x* from DAQP and Clarabel
called directly (forceqp.bench.fuzz.oracle, which keeps x* only when the two agree).

What each test records (today's behaviour, asserted, so a change shows up here):
- F1_132 (feasible, deep inside its box): OSQP ``high`` says PRIMAL_INFEASIBLE; the backend no
  longer reports ``infeasible`` (the least-squares stage finds r* ≈ 0) but ``inaccurate`` with
  the reason in ``info``. No QP backend reports it infeasible.
- F4_20 (near-singular): ProxQP claims "solved" at about 1.8× the optimal objective (its x is
  feasible, so the loop's feasibility check lets it through): kept visible as ``optimal``,
  with the native word beside it — not silently relabelled.
- F5_523 (an upper bound within 8e-4 of 0): Clarabel ``high`` and PIQP ``high`` (through
  qpsolvers) claim "solved" 1.7e-5 from the optimum: kept as ``optimal``.
- F4_159 (LP-infeasible by 1.3e-4): nobody says ``optimal``; every ``infeasible`` is confirmed.
- F2_852 → F2_853, F4_77 → F4_78 (pairs that broke the reference's warm start): solved in
  sequence by one object of each QP-solver backend, an ``optimal`` stays feasible.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from forceqp import solvers
from forceqp.bench import fuzz
from forceqp.control.problem import step_problem
from forceqp.solvers import CHECK_TOL, Status

DATA = Path(__file__).resolve().parents[1] / "data" / "step_qp_traps.npz"
QP = (["osqp", "proxqp", "clarabel"] + ["qpsolvers:" + s for s in
      ("clarabel", "daqp", "highs", "osqp", "piqp", "proxqp", "quadprog", "scs")])
PROFILES = ("default", "high")


def case(name: str) -> qpsolvers.Problem:
    with np.load(DATA) as d:
        return step_problem(d[f"{name}_A"], d[f"{name}_b"], d[f"{name}_lb"], d[f"{name}_ub"])


def _residual(pr, x) -> float:
    return max(float(np.max(np.abs(pr.A @ x - pr.b))), float(np.max(np.maximum(pr.lb - x, x - pr.ub))), 0.0)


@pytest.fixture(scope="module")
def oracles():
    return {k: fuzz.oracle(case(k)) for k in ("F1_132", "F4_20", "F5_523", "F4_159", "F2_853", "F4_78")}


def test_the_oracle_agrees_with_the_cases_readme(oracles):
    """Independent facts from the README: feasibility, optimal objectives, the infeasibility gap."""
    assert oracles["F1_132"].r_star <= 1e-12 and oracles["F1_132"].x_star is not None
    x = oracles["F4_20"].x_star
    assert x is not None and abs(x @ x - 0.0655) < 5e-4
    assert 1.2e-4 < oracles["F4_159"].r_star < 1.4e-4
    assert oracles["F5_523"].x_star is not None


def test_osqp_high_false_infeasible_is_not_reported_infeasible(oracles):
    sol = solvers.make("osqp", profile="high").solve(case("F1_132"))
    # OSQP's own verdict (recorded): primal infeasible, on a feasible problem
    assert "infeasible" in sol.info["native_status"].lower()
    assert sol.status is Status.INACCURATE
    assert "not confirmed" in sol.info["unconfirmed_infeasible"]
    assert sol.info["stage1_residual"] <= 1e-9
    assert np.all(sol.x == 0.0)  # OSQP gave no usable x; the loop falls back


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("name", QP)
def test_no_backend_calls_the_feasible_case_infeasible(name, profile):
    pr = case("F1_132")
    sol = solvers.make(name, profile=profile).solve(pr)
    assert sol.status is not Status.INFEASIBLE, (name, sol.info)
    if sol.status is Status.OPTIMAL:
        assert _residual(pr, sol.x) <= CHECK_TOL[profile]


@pytest.mark.parametrize("profile", PROFILES)
def test_proxqp_suboptimal_answer_stays_visible(profile, oracles):
    """Recorded: ProxQP (both profiles) claims "solved" on F4_20 at ≈ 1.77× the optimum.

    The answer is feasible, so the loop's check (a feasibility check) keeps it ``optimal``:
    the status is the solver's claim, with its native word; neither hidden nor upgraded.
    """
    pr = case("F4_20")
    sol = solvers.make("proxqp", profile=profile).solve(pr)
    f_star = float(oracles["F4_20"].x_star @ oracles["F4_20"].x_star)
    assert sol.info["native_status"].endswith("PROXQP_SOLVED")
    assert sol.status is Status.OPTIMAL
    assert _residual(pr, sol.x) <= CHECK_TOL[profile]
    assert float(sol.x @ sol.x) > 1.5 * f_star  # wrong, as the solver says it (measured 1.77×)


@pytest.mark.parametrize("name", ["clarabel", "qpsolvers:clarabel", "qpsolvers:piqp"])
def test_interior_point_answers_near_a_tight_bound_stay_visible(name, oracles):
    """Recorded: at ``high``, Clarabel and PIQP claim "solved" 1.7e-5 / 2e-5 from x* on F5_523."""
    pr = case("F5_523")
    sol = solvers.make(name, profile="high").solve(pr)
    dist = float(np.max(np.abs(sol.x - oracles["F5_523"].x_star)))
    assert sol.info["native_status"].lower().endswith("solved")
    assert sol.status is Status.OPTIMAL
    assert _residual(pr, sol.x) <= CHECK_TOL["high"]
    assert 1e-6 < dist < 1e-4, dist  # the solver's own inaccuracy, kept visible


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("name", QP)
def test_infeasible_case_is_never_optimal_and_infeasible_is_confirmed(name, profile):
    pr = case("F4_159")
    sol = solvers.make(name, profile=profile).solve(pr)
    assert sol.status is not Status.OPTIMAL, (name, sol.info)
    native = sol.info["native_status"].lower()
    if "infeas" in native or native == "not found":
        # the solver's verdict (or its bare failure) is confirmed: r* = 1.3e-4 > feas_tol
        assert sol.status is Status.INFEASIBLE, (name, sol.info)
        assert sol.info["stage1_residual"] > 1e-9 and "infeasible_by" in sol.info
    else:  # recorded: OSQP default claims "solved" with a residual the loop's check rejects
        assert name in ("osqp", "qpsolvers:osqp") and profile == "default", (name, sol.info)
        assert sol.status is Status.INACCURATE and "downgraded" in sol.info
    assert np.all(np.isfinite(sol.x))


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("name", QP)
def test_warm_start_pairs(name, profile, oracles):
    backend = solvers.make(name, profile=profile)
    for first, second in (("F2_852", "F2_853"), ("F4_77", "F4_78")):
        backend.solve(case(first))
        pr = case(second)
        sol = backend.solve(pr)
        assert np.all(np.isfinite(sol.x))
        if sol.status is Status.OPTIMAL:
            assert _residual(pr, sol.x) <= CHECK_TOL[profile], (name, second)
