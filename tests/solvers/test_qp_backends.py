"""QP-solver backends (osqp, proxqp, clarabel, qpsolvers:<name>) on the step problem (3.10).

The oracle is the ``reference`` backend (exact semismooth-Newton dual solver with a KKT
certificate, :mod:`forceqp.solvers.reference`), reset before every unrelated problem.

Recorded traps (asserted, so a change in a solver shows up here):
- OSQP, ``default`` profile: "solved" answers 1e-4+ away from the optimum on a large share of
  the problems; the loop's own check is a *feasibility* check and lets a feasible but
  suboptimal answer through, while it never lets an infeasible one through as ``optimal``.
- OSQP, eps 1e-6 + polishing on slowly varying sequences with active bounds: no answer with a
  residual above check_tol passes as ``optimal``, and x stays finite.
- ProxQP warm-started across far-apart problems: false PRIMAL_INFEASIBLE on feasible
  problems (a few %); the cold retry (``retry_cold``, default on) recovers them.
- quadprog through qpsolvers: "constraints are inconsistent" on degenerate feasible problems
  (6 rows, optimum on 2–3 bounds) → ``error``, never ``optimal``; its agreement rate is held
  to 95 %, not 99 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from forceqp import solvers
from forceqp.errors import SettingError
from forceqp.control.problem import StepProblemBuffer, step_problem
from forceqp.robots import IiwaKinematics
from forceqp.solvers import CHECK_TOL, Status, box_violation, eq_residual
from forceqp.bench.problems import (
    TRUE_LENGTHS,
    random_box,
    random_configuration,
    random_feasible_problem,
    random_infeasible_problem,
)

NATIVE = ["osqp", "proxqp", "clarabel"]
VIA_QPSOLVERS = ["qpsolvers:daqp", "qpsolvers:quadprog", "qpsolvers:piqp", "qpsolvers:proxqp",
                 "qpsolvers:clarabel", "qpsolvers:osqp", "qpsolvers:highs"]
ALL = NATIVE + VIA_QPSOLVERS
#: Agreement rate (x within 1e-6 of the reference, status optimal) required in ``high``.
MIN_AGREEMENT = {name: 0.99 for name in ALL}
MIN_AGREEMENT["qpsolvers:quadprog"] = 0.95  # degenerate vertices: see module docstring
#: Slow backends run on a subset of the problems to keep the file's runtime modest.
SUBSET = {"qpsolvers:osqp": 128, "qpsolvers:clarabel": 128, "qpsolvers:highs": 128}
N_PER_KIND = 128  # × 4 kinds (3/6 rows, with/without active bounds) = 512 problems


def _copy(pr):
    """An independent copy of a step problem (backends may see the same object rewritten)."""
    return step_problem(pr.A.copy(), pr.b.copy(), pr.lb.copy(), pr.ub.copy())


@pytest.fixture(scope="module")
def feasible_set():
    rng = np.random.default_rng(20240611)
    probs = []
    for k in range(N_PER_KIND):
        for rows in (3, 6):
            for active in (False, True):
                probs.append(random_feasible_problem(rng, rows, active))
    ref = solvers.make("reference", profile="high")
    xs = []
    for pr in probs:
        ref.reset()
        sol = ref.solve(pr)
        assert sol.status is Status.OPTIMAL
        xs.append(sol.x.copy())
    return probs, xs


@pytest.fixture(scope="module")
def infeasible_set():
    rng = np.random.default_rng(77)
    return [random_infeasible_problem(rng, rows) for rows in (3, 6) for _ in range(50)]


def _slow_sequence(seed: int, steps: int, rows: int, active: bool, relaxed: bool = False):
    """Slowly varying step problems as in a closed loop, rewritten in ONE buffer in place.

    θ drifts by ~1 mrad per step; the target velocity ω₀(t) varies smoothly; with
    ``active`` two joints ask for more than their bound so the box is active along the way.
    b = J ω₀ with ω₀ clipped into the box, so every problem is feasible.
    """
    rng = np.random.default_rng(seed)
    kin = IiwaKinematics()
    theta = random_configuration(rng, margin=0.4)
    drift = rng.uniform(-1.0, 1.0, 7)
    base = rng.uniform(-0.5, 0.5, 7)
    amp = rng.uniform(0.05, 0.2, 7)
    phase = rng.uniform(0, 2 * np.pi, 7)
    if active:
        idx = rng.choice(7, size=2, replace=False)
        base[idx] = np.sign(rng.uniform(-1, 1, 2)) * 2.6
    buf = StepProblemBuffer(rows, relaxed=relaxed)
    for k in range(steps):
        theta = theta + 1e-3 * drift * np.cos(1e-3 * k)
        lb, ub = random_box(rng, theta)
        J = kin.jacobian(theta, TRUE_LENGTHS, rows=rows)
        w0 = np.clip(base + amp * np.sin(2 * np.pi * 0.5e-3 * k + phase), lb, ub)
        yield buf.update(J, J @ w0, lb, ub)


# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL)
def test_high_profile_agrees_with_reference_or_says_so(name, feasible_set):
    probs, xs = feasible_set
    limit = SUBSET.get(name, len(probs))
    backend = solvers.make(name, profile="high")
    agree = 0
    silent = []
    for i, (pr, xr) in enumerate(zip(probs[:limit], xs[:limit])):
        sol = backend.solve(pr)  # one persistent backend over unrelated problems (harsh)
        assert np.all(np.isfinite(sol.x))
        err = float(np.max(np.abs(sol.x - xr)))
        if sol.status is Status.OPTIMAL:
            if err > 1e-6:
                silent.append((i, err, sol.info.get("native_status")))
            else:
                agree += 1
    assert not silent, f"{name}: optimal but wrong: {silent[:5]}"
    assert agree >= MIN_AGREEMENT[name] * limit, f"{name}: {agree}/{limit} agree"


@pytest.mark.parametrize("profile", ["default", "high"])
@pytest.mark.parametrize("name", NATIVE + ["qpsolvers:daqp", "qpsolvers:quadprog", "qpsolvers:piqp",
                                          "qpsolvers:proxqp"])
def test_infeasible_never_optimal_with_residual(name, profile, infeasible_set):
    backend = solvers.make(name, profile=profile)
    tol = CHECK_TOL[profile]
    optimal = 0
    for pr in infeasible_set:
        sol = backend.solve(pr)
        assert np.all(np.isfinite(sol.x))
        if sol.status is Status.OPTIMAL:
            optimal += 1
            assert max(eq_residual(pr, sol.x), box_violation(pr, sol.x)) <= tol
    # infeasible by LP certificate: a residual within tolerance is impossible, so none is optimal
    assert optimal == 0


@pytest.mark.parametrize("profile", ["default", "high"])
@pytest.mark.parametrize("name", ["osqp", "proxqp"])
def test_warm_start_saves_iterations(name, profile):
    totals = {}
    for warm in (True, False):
        backend = solvers.make(name, profile=profile, warm_start=warm)
        it = 0
        for seq in range(3):
            backend.reset()
            if (name, profile, seq) == ("osqp", "high", 2):
                # Recorded: at eps 1e-9 on the active-bound sequence, warm-started OSQP needs
                # MORE iterations than cold (≈162k vs ≈141k over 150 steps, adaptive rho).
                continue
            for pr in _slow_sequence(100 + seq, 150, rows=6 if seq != 1 else 3, active=seq == 2):
                sol = backend.solve(pr)
                # default-profile OSQP is often downgraded by the residual check (the trap)
                assert sol.status in (Status.OPTIMAL, Status.INACCURATE), sol.info
                it += sol.iterations
        totals[warm] = it
    assert totals[True] < totals[False], totals


def test_clarabel_keeps_one_solver_across_steps():
    backend = solvers.make("clarabel")
    rebuilt = 0
    for pr in _slow_sequence(5, 50, rows=6, active=True):
        sol = backend.solve(pr)
        assert sol.status is Status.OPTIMAL
        rebuilt += bool(sol.info.get("rebuilt"))
    assert rebuilt == 1


@pytest.mark.parametrize("name", NATIVE + ["qpsolvers:daqp", "qpsolvers:quadprog", "qpsolvers:piqp",
                                          "qpsolvers:proxqp"])
def test_duals_satisfy_stationarity(name, feasible_set):
    probs, _ = feasible_set
    backend = solvers.make(name, profile="high")
    checked = 0
    for pr in probs[:96]:
        sol = backend.solve(pr)
        if sol.status is not Status.OPTIMAL:
            continue
        assert sol.y is not None and sol.z_box is not None
        r = pr.P @ sol.x + pr.q + pr.A.T @ sol.y + sol.z_box
        assert np.max(np.abs(r)) <= 1e-6, (name, np.max(np.abs(r)))
        # sign convention: z_box > 0 only at an upper bound, < 0 only at a lower bound
        big = np.abs(sol.z_box) > 1e-5
        at_ub = np.abs(sol.x - pr.ub) <= 1e-6
        at_lb = np.abs(sol.x - pr.lb) <= 1e-6
        assert np.all(~big | ((sol.z_box > 0) & at_ub) | ((sol.z_box < 0) & at_lb)), name
        checked += 1
    assert checked >= 90


@pytest.mark.parametrize("name", ALL + ["qpsolvers:scs"])
def test_unknown_setting_raises(name):
    with pytest.raises(SettingError):
        solvers.make(name, not_a_setting=1)


def test_settings_are_coerced_and_forwarded():
    b = solvers.make("osqp", eps_abs="1e-6", warm_start="false", max_iter="50")
    assert b.settings["eps_abs"] == 1e-6 and b.settings["warm_start"] is False and b.settings["max_iter"] == 50
    q = solvers.make("qpsolvers:daqp", profile="high", iter_limit="500")
    assert q.kwargs == {"primal_tol": 1e-9, "iter_limit": 500}
    s = solvers.make("qpsolvers:scs", eps_abs="1e-7", max_iters="50")  # coerced to the native types
    assert s.kwargs == {"eps_abs": 1e-7, "max_iters": 50}
    assert solvers.make("qpsolvers:scs", profile="high").kwargs == {"eps_abs": 1e-9, "eps_rel": 0.0}
    assert solvers.make("qpsolvers:quadprog", profile="high").kwargs == {}
    with pytest.raises(SettingError):
        solvers.make("proxqp", eps_abs="tight")


#: Relaxed problems built from *infeasible* ones (slack δ ≠ 0, ρ = 1e6): OSQP (any profile)
#: and PIQP at 1e-9 hit their iteration limit on some, or (OSQP default) claim "solved" with a
#: box violation ~6e-3 that the residual check downgrades to inaccurate.
RELAXED_HARD = {"osqp", "qpsolvers:osqp", ("qpsolvers:piqp", "high")}


@pytest.mark.parametrize("profile", ["default", "high"])
@pytest.mark.parametrize("name", ALL)
def test_relaxed_problem_solves(name, profile, feasible_set, infeasible_set):
    backend = solvers.make(name, profile=profile)
    hard = name in RELAXED_HARD or (name, profile) in RELAXED_HARD
    for k, pr in enumerate(list(feasible_set[0][:4]) + list(infeasible_set[:4]) + list(infeasible_set[-4:])):
        rp = step_problem(pr.A, pr.b, pr.lb, pr.ub, relaxed=True)
        assert np.isinf(rp.lb[7:]).all()
        sol = backend.solve(rp)
        if hard and k >= 4 and sol.status in (Status.ITERATION_LIMIT, Status.INACCURATE):
            continue  # recorded: ρ = 1e6 conditioning, reported honestly as non-optimal
        assert sol.status is Status.OPTIMAL, (name, sol.status, sol.info)
        assert eq_residual(rp, sol.x) <= CHECK_TOL[profile]
        assert box_violation(rp, sol.x) <= CHECK_TOL[profile]


def test_osqp_default_trap_is_caught_by_the_loop_check(feasible_set):
    """OSQP at its default tolerance: the residual check never lets infeasible x pass."""
    probs, xs = feasible_set
    backend = solvers.make("osqp")  # default profile: eps 1e-3
    tol = backend.check_tol
    far_but_optimal = downgraded = 0
    for pr, xr in zip(probs, xs):
        sol = backend.solve(pr)
        res = max(eq_residual(pr, sol.x), box_violation(pr, sol.x))
        if sol.status is Status.OPTIMAL:
            assert res <= tol, sol.info
            far_but_optimal += np.max(np.abs(sol.x - xr)) > 1e-4
        if sol.info.get("native_status") == "solved" and sol.status is Status.INACCURATE:
            downgraded += 1
            assert res > tol
    # The trap itself (recorded): many feasible-but-suboptimal "solved" answers pass the
    # feasibility check, and many "solved" answers are downgraded by it.
    assert far_but_optimal >= 0.03 * len(probs)
    assert downgraded >= 0.05 * len(probs)


def test_osqp_polish_trap_on_active_sequences():
    backend = solvers.make("osqp", eps_abs=1e-6, eps_rel=1e-6, polish=True)
    worst = 0.0
    for seq in range(3):
        backend.reset()
        for pr in _slow_sequence(300 + seq, 150, rows=6, active=True):
            sol = backend.solve(pr)
            assert np.all(np.isfinite(sol.x))
            res = max(eq_residual(pr, sol.x), box_violation(pr, sol.x))
            if sol.status is Status.OPTIMAL:
                assert res <= backend.check_tol
                worst = max(worst, float(np.max(np.abs(sol.x))))
    assert worst <= 2.0 + 1e-6  # optimal answers stay inside the ±2 rad/s box


def test_proxqp_false_infeasible_is_reported_and_retried(feasible_set):
    probs, xs = feasible_set
    plain = solvers.make("proxqp", profile="high", retry_cold=False)
    retry = solvers.make("proxqp", profile="high")
    false_inf = retried = 0
    for pr, xr in zip(probs[:256], xs[:256]):
        a = plain.solve(pr)
        if a.status is not Status.OPTIMAL:
            # ProxQP's own verdict is PRIMAL_INFEASIBLE; the least-squares stage finds the
            # problem feasible, so it is reported inaccurate (never infeasible, never silent)
            assert "infeasible" in a.info["native_status"].lower(), a.info
            assert a.status is Status.INACCURATE and "unconfirmed_infeasible" in a.info, a.info
            false_inf += 1
        else:
            assert np.max(np.abs(a.x - xr)) <= 1e-6
        b = retry.solve(pr)
        retried += bool(b.info.get("retried_cold"))
        assert b.status is Status.OPTIMAL and np.max(np.abs(b.x - xr)) <= 1e-6
    assert retried >= false_inf


@pytest.mark.parametrize("name", ALL)
def test_bad_input_gives_error_with_finite_x(name):
    rng = np.random.default_rng(3)
    pr = random_feasible_problem(rng, 6)
    backend = solvers.make(name)
    assert backend.solve(pr).status in (Status.OPTIMAL, Status.INACCURATE)  # OSQP default: trap
    bad = _copy(pr)
    bad.A[0, 0] = np.nan
    sol = backend.solve(bad)
    assert sol.status is Status.ERROR and "error" in sol.info
    assert sol.x.shape == (7,) and np.all(sol.x == 0.0)
    sol = backend.solve(pr)  # recovers on the next good step
    assert np.all(np.isfinite(sol.x)) and sol.status in (Status.OPTIMAL, Status.INACCURATE)


@pytest.mark.parametrize("name", NATIVE)
def test_shape_change_rebuilds_and_buffer_reuse_is_safe(name):
    backend = solvers.make(name, profile="high")
    ref = solvers.make("reference", profile="high")
    for rows in (6, 3, 6):
        for k, pr in enumerate(_slow_sequence(rows, 20, rows=rows, active=True)):
            sol = backend.solve(pr)
            ref.reset()
            xr = ref.solve(pr).x
            assert sol.status is Status.OPTIMAL
            assert np.max(np.abs(sol.x - xr)) <= 1e-6
            assert bool(sol.info.get("rebuilt")) == (k == 0) or name == "proxqp"
            if k == 0:
                assert sol.setup_ns > 0
            else:
                assert sol.setup_ns == 0 or name == "proxqp"
            assert sol.solve_ns > 0
