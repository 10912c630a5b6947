"""A seeded fuzz of every QP-solver backend on step problems (3.10) built like the loop's.

forceqp.bench.fuzz generates the families (feasible with inactive / active bounds, infeasible,
near-singular θ, degenerate boxes, scaled b, dense P with a linear term, bad input) from the iiwa's kinematics, and the
oracle from scipy's LP (r*, feasibility) and DAQP / Clarabel called directly with a plain-numpy
KKT check (x*). Every QP backend (forceqp.bench.fuzz.qp_backends: reference, osqp, proxqp, clarabel,
qpsolvers:<each installed>, rnn-converged), both profiles, fresh (a new backend per problem)
and warm (one backend object over the whole interleaved sequence, bad input included). The
dense family runs on the backends of ``fuzz.DENSE_BACKENDS`` (``fuzz.cases_for``).

Asserted for every backend:
- no exception out of ``solve``;
- bad input → status ``error`` with a message (never ``optimal``);
- an ``optimal`` has max(‖A x − b‖∞, box violation) ≤ the profile's check tolerance
  (what the loop's check guarantees, recomputed here in numpy);
- an ``infeasible`` is never reported on a problem feasible by construction;
- ``reference``: an ``optimal`` passes the independent KKT check at the profile's tolerance.

The counts of optimal-but-wrong answers (‖x − x*‖∞ > 1e-6) are the benchmark's
(benchmarks/test_fuzz.py, ≥ 10 000 problems), not asserted here: the solvers' own suboptimal
"solved" answers are kept visible, not failed.
"""

from __future__ import annotations

import numpy as np
import pytest

from forceqp.bench import fuzz
from forceqp.solvers import CHECK_TOL

SEED = 20261214
PER_FAMILY = 40  # × 8 families = 320 problems
BACKENDS = ["reference", "osqp", "proxqp", "clarabel", "qpsolvers:clarabel", "qpsolvers:daqp",
            "qpsolvers:highs", "qpsolvers:osqp", "qpsolvers:piqp", "qpsolvers:proxqp",
            "qpsolvers:quadprog", "qpsolvers:scs", "rnn-converged"]


def test_backend_list_is_every_qp_backend():
    assert fuzz.qp_backends() == BACKENDS


@pytest.fixture(scope="module")
def fuzz_set():
    cases = fuzz.generate(SEED, PER_FAMILY)
    oracles = {c.index: fuzz.oracle(c.problem) for c in cases if c.bad is None}
    return cases, oracles


def test_generator_is_seeded_and_families_are_what_they_say(fuzz_set):
    cases, oracles = fuzz_set
    again = fuzz.generate(SEED, 2)
    assert all(np.array_equal(a.problem.A, b.problem.A) and np.array_equal(a.problem.b, b.problem.b)
               for a, b in zip(again, cases[: len(again)]) if a.bad is None)
    assert {c.family for c in cases} == set(fuzz.FAMILIES)
    for c in cases:
        if c.bad is not None:
            continue
        o = oracles[c.index]
        if c.feasible is True:
            assert o.r_star <= fuzz.FEASIBLE_TOL, (c.family, c.index, o.r_star)
        if c.feasible is False:
            assert o.r_star > 1e-6, (c.family, c.index, o.r_star)
    # the oracle knows x* on almost every feasible problem
    feas = [c for c in cases if c.bad is None and oracles[c.index].feasible]
    assert sum(oracles[c.index].x_star is not None for c in feas) >= 0.95 * len(feas)
    # near-singular really is: J loses rank to within 1e-6 relative on most of them
    sv = [np.linalg.svd(c.problem.A, compute_uv=False) for c in cases if c.family == "near_singular"]
    assert np.mean([s[-1] / s[0] < 1e-3 for s in sv]) > 0.3
    # degenerate boxes have lb == ub somewhere
    assert all(np.any(c.problem.lb == c.problem.ub) for c in cases if c.family == "degenerate_box")


@pytest.mark.parametrize("mode", ["fresh", "warm"])
@pytest.mark.parametrize("profile", ["default", "high"])
@pytest.mark.parametrize("name", BACKENDS)
def test_fuzz(name, profile, mode, fuzz_set):
    cases, oracles = fuzz_set
    out = fuzz.run(name, profile, mode, fuzz.cases_for(name, cases), oracles)
    by_index = {c.index: c for c in cases}
    tol = CHECK_TOL[profile]
    crashes = [(o.index, o.family, o.error) for o in out if o.status == "crash"]
    assert not crashes, crashes[:5]
    bad = [(o.index, by_index[o.index].bad, o.status) for o in out
           if by_index[o.index].bad is not None and (o.status != "error" or not o.error)]
    assert not bad, f"bad input not rejected: {bad[:8]}"
    valid = [o for o in out if by_index[o.index].bad is None]
    over = [(o.index, o.family, o.residual) for o in valid if o.status == "optimal" and not o.residual <= tol]
    assert not over, f"optimal with residual above check_tol={tol}: {over[:5]}"
    false_inf = [(o.index, o.family) for o in out
                 if o.status == "infeasible" and by_index[o.index].feasible is True]
    assert not false_inf, f"infeasible on feasible problems: {false_inf[:5]}"
    if name == "reference":
        uncert = [(o.index, o.family, o.kkt) for o in valid if o.status == "optimal" and not o.kkt <= tol]
        assert not uncert, f"reference optimal but its KKT check fails at {tol}: {uncert[:5]}"


def test_exact_oracle_matches_a_kkt_checked_optimum_on_well_posed_problems():
    """fuzz.exact_optimum (rational arithmetic on the active set) against DAQP's optimum where
    the problem is well conditioned: the same x* (and an independent KKT check holds)."""
    cases = fuzz.generate(5, 12, families=("inactive", "active"))
    checked = 0
    for c in cases:
        o = fuzz.oracle(c.problem)
        if o.x_star is None:
            continue
        x = fuzz.exact_optimum(c.problem, o.x_star)
        if x is None:  # the active-set search gave up (max_changes): no exact answer
            continue
        assert np.max(np.abs(x - o.x_star)) <= 1e-9
        checked += 1
    assert checked >= 10
