"""Tests of the chapter's own methods: the RNN (3.11a,b) backends and the PJMI baselines (§3.4.2).

Oracle: the exact ``reference`` backend (src/forceqp/solvers/reference/, semismooth Newton on
the dual with a KKT certificate), high profile.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers

import forceqp
from forceqp import solvers
from forceqp.errors import SettingError
from forceqp.problem import StepProblemBuffer, step_problem
from forceqp.robots import IiwaKinematics
from forceqp.solvers import Status
from forceqp.testing import (
    TRUE_LENGTHS,
    random_box,
    random_feasible_problem,
    random_infeasible_problem,
)

KIN = IiwaKinematics()
INTEGRATORS = ("expmid", "expeuler", "euler", "rk4")


@pytest.fixture(scope="module")
def reference():
    return solvers.make("reference", profile="high")


def well_conditioned(rng, rows, active=False, smin=0.15):
    """A feasible problem whose Jacobian has σ_min ≥ smin (and, if active, at least one bound
    active at the optimum with a full-rank free part)."""
    ref = solvers.make("reference", profile="high")
    while True:
        pr = random_feasible_problem(rng, rows=rows, active=active)
        if np.linalg.svd(pr.A, compute_uv=False)[-1] < smin:
            continue
        if active:
            x = ref.solve(pr).x
            free = (x > pr.lb + 1e-7) & (x < pr.ub - 1e-7)
            if free.all() or free.sum() < rows:
                continue
            if np.linalg.svd(pr.A[:, free], compute_uv=False)[-1] < smin / 2:
                continue
        return pr


def slowly_varying(rng, steps=2000, rows=6, dt=1e-3, amp=0.6, cap=None):
    """A sequence of step problems along a slow joint trajectory: θ(t) = θc + 0.3 sin(2πft+φ)
    (f ≤ 0.3 Hz), b(t) = J(θ(t)) ω_r(t), ω_r a smooth-started (ω_r(0) = 0) cosine of ≤ 0.5 Hz and
    amplitude ≤ amp rad/s. ``cap`` tightens one joint's box to ±cap (active bounds)."""
    th0 = rng.uniform(-1.2, 1.2, 7)
    ph, f = rng.uniform(0, 2 * np.pi, 7), rng.uniform(0.1, 0.3, 7)
    wa, wf, wp = rng.uniform(-amp, amp, 7), rng.uniform(0.2, 0.5, 7), rng.uniform(0, 2 * np.pi, 7)
    j = int(rng.integers(7))
    seq = []
    for k in range(steps):
        t = k * dt
        th = th0 + 0.3 * np.sin(2 * np.pi * f * t + ph)
        J = KIN.jacobian(th, TRUE_LENGTHS, rows=rows)
        lb, ub = random_box(rng, th)
        if cap is not None:
            lb[j], ub[j] = max(lb[j], -cap), min(ub[j], cap)
        u = min(1.0, t / 0.5)
        w = u * u * (3 - 2 * u) * wa * np.cos(2 * np.pi * wf * t + wp)
        seq.append((J, J @ w, lb, ub))
    return seq


def run_sequence(backend, seq, rows):
    """Feed the sequence through one in-place problem (as the loop does); outputs and solutions."""
    buf = StepProblemBuffer(rows)
    out = []
    for J, b, lb, ub in seq:
        out.append(backend.solve(buf.update(J, b, lb, ub)))
    return out


@pytest.fixture(scope="module")
def smooth_seq():
    return slowly_varying(np.random.default_rng(11), rows=6)


@pytest.fixture(scope="module")
def active_seq():
    return slowly_varying(np.random.default_rng(1), rows=3, cap=0.05)


# ---------------------------------------------------------------------------------------
# Theorem 3.1: the fixed point is the QP optimum
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("profile", ["default", "high"])
def test_rnn_converged_equals_qp_optimum(reference, profile):
    rng = np.random.default_rng(0)
    backend = solvers.make("rnn-converged", profile=profile)
    assert backend.is_qp_solver
    for k in range(24):
        rows = 6 if k % 2 else 3
        pr = well_conditioned(rng, rows, active=(k % 3 == 2 and rows == 3))
        ref = reference.solve(pr)
        sol = backend.solve(pr)
        assert ref.status is Status.OPTIMAL
        assert sol.status is Status.OPTIMAL, sol.info
        assert np.max(np.abs(sol.x - ref.x)) < 1e-6
        assert sol.info["eq_residual"] <= backend.settings["tol"]
        assert sol.iterations > 0
        # duals in base.py's convention (y = 2λ): P x + q + Aᵀy + z = 0, and equal to the reference's
        assert np.max(np.abs(pr.P @ sol.x + pr.q + pr.A.T @ sol.y + sol.z_box)) < 1e-9
        assert np.max(np.abs(sol.y - ref.y)) < 1e-5 * (1 + np.max(np.abs(ref.y)))


def test_rnn_converged_relaxed_and_general_diagonal_p(reference):
    rng = np.random.default_rng(5)
    backend = solvers.make("rnn-converged", profile="high")
    for k in range(6):
        p = well_conditioned(rng, 6 if k % 2 else 3)
        relaxed = step_problem(p.A, p.b, p.lb, p.ub, relaxed=True)
        general = qpsolvers.Problem(p.P * np.diag(rng.uniform(0.5, 2.0, 7)), 0.3 * rng.normal(size=7),
                                    None, None, p.A, p.b, p.lb, p.ub)
        for pr in (relaxed, general):
            ref, sol = reference.solve(pr), backend.solve(pr)
            assert sol.status is Status.OPTIMAL
            assert np.max(np.abs(sol.x - ref.x)) < 1e-6


def test_plain_rnn_converges_to_qp_optimum_on_a_held_problem(reference):
    """The printed network itself (no preconditioning), held on one problem for 1.5 s, reaches
    the optimum: slowest mode ε/σ_min² ≤ 2 ms / 0.3² ≈ 22 ms."""
    rng = np.random.default_rng(2)
    for active in (False, True):
        pr = well_conditioned(rng, 3, active=active, smin=0.3)
        ref = reference.solve(pr)
        rnn = solvers.make("rnn")
        for _ in range(1500):
            sol = rnn.solve(pr)
        assert sol.status is Status.OPTIMAL
        assert np.max(np.abs(sol.x - ref.x)) < 1e-6
        assert np.max(np.abs(sol.y - ref.y)) < 1e-5 * (1 + np.max(np.abs(ref.y)))
        assert sol.iterations == rnn.substeps == 40


def test_rnn_converged_reports_infeasible_and_iteration_limit():
    rng = np.random.default_rng(3)
    backend = solvers.make("rnn-converged")
    for _ in range(3):
        sol = backend.solve(random_infeasible_problem(rng))
        assert sol.status is Status.INFEASIBLE
        assert np.all(np.isfinite(sol.x))
        assert backend.state()[1].max() == 0.0  # wind-up not carried over
    few = solvers.make("rnn-converged", max_substeps=3)
    sol = few.solve(well_conditioned(rng, 6))
    assert sol.status is Status.ITERATION_LIMIT and sol.iterations == 3


# ---------------------------------------------------------------------------------------
# The box, sub-stepping, integrators
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_plain_rnn_keeps_every_bound_exactly(active_seq, integrator):
    """ω is a convex combination of its previous value and projections onto Ω: once in the box
    it never leaves it, not even by rounding — checked exactly, on a sequence with active bounds."""
    rnn = solvers.make("rnn", integrator=integrator)
    sols = run_sequence(rnn, active_seq, 3)
    n_active = 0
    for sol, (_, _, lb, ub) in zip(sols, active_seq):
        assert np.all(sol.x >= lb) and np.all(sol.x <= ub)
        assert sol.info["box_violation"] == 0.0
        n_active += bool(np.min(np.minimum(sol.x - lb, ub - sol.x)) < 1e-4)
    assert n_active > 500  # the bounds really are active (approached from inside, e^{−t/ε})


def test_moving_box_state_relaxes_in_and_project_state_forces_it():
    """When the box shrinks under a state sitting on its bound, the carried ω is outside the new
    box; the network does not push it further out, and the violation decays at least like
    e^{−dt/ε} per period. ``project_state`` clips it in first (violation exactly 0)."""
    rng = np.random.default_rng(4)
    pr = well_conditioned(rng, 3)
    j = int(np.argmax(solvers.make("reference").solve(pr).x))
    pr.ub[j] = 0.0  # make joint j's upper bound active...
    ub0 = pr.ub.copy()
    for project in (False, True):
        rnn = solvers.make("rnn", project_state=project)
        for _ in range(500):
            rnn.solve(pr)
        xj = rnn.state()[0][j]
        viol = []
        for k in range(20):  # ...then shrink it by 0.01 rad/s per step
            pr.ub[j] -= 0.01
            sol = rnn.solve(pr)
            viol.append(sol.info["box_violation"])
        if project:
            assert max(viol) == 0.0
        else:
            assert max(viol) > 0.0
            assert max(viol) <= 0.01 * math.exp(-0.5) / (1 - math.exp(-0.5)) + 1e-12
            assert xj <= 0.0
        pr.ub[:] = ub0


def test_substep_convergence_on_slowly_varying_sequences(smooth_seq, active_seq):
    """Halving h (40 → 80 sub-steps per 1 ms period, h = ε/80 → ε/160) changes the 2000-step
    output sequence by < 1e-6 rad/s (default integrator, 6-row smooth and 3-row active-bound
    sequences)."""
    for seq, rows in ((smooth_seq, 6), (active_seq, 3)):
        a = np.array([s.x for s in run_sequence(solvers.make("rnn"), seq, rows)])
        b = np.array([s.x for s in run_sequence(solvers.make("rnn", substeps=80), seq, rows)])
        assert np.max(np.abs(a)) > 0.05  # the sequence moves
        assert np.max(np.abs(a - b)) < 1e-6


def test_integrators_agree(active_seq):
    """All four schemes approximate the same flow: against RK4 with 200 sub-steps, the
    second-order ``expmid`` (default) and ``rk4`` are within 2e-6 rad/s, the first-order
    ``expeuler``/``euler`` within 2e-4."""
    seq = active_seq[:1000]
    fine = np.array([s.x for s in run_sequence(solvers.make("rnn", integrator="rk4", substeps=200), seq, 3)])
    tol = {"expmid": 2e-6, "rk4": 2e-6, "expeuler": 2e-4, "euler": 2e-4}
    for integ in INTEGRATORS:
        x = np.array([s.x for s in run_sequence(solvers.make("rnn", integrator=integ), seq, 3)])
        assert np.max(np.abs(x - fine)) < tol[integ], integ


def test_dt_and_epsilon_settings_set_substeps():
    """h = ε/80 unless ``substeps`` is given: ⌈80·dt/ε⌉ sub-steps per period."""
    rnn = solvers.make("rnn")
    assert (rnn.dt, rnn.epsilon, rnn.substeps) == (0.001, 0.002, 40)
    half = solvers.make("rnn", dt=0.0005)
    assert half.substeps == 20 and math.isclose(half.h_over_eps, 1 / 80)
    assert solvers.make("rnn", epsilon=0.001).substeps == 80
    assert solvers.make("rnn", dt=0.001, epsilon=0.003).substeps == 27  # ⌈26.67⌉
    user = solvers.make("rnn", dt=0.002, epsilon=0.004, substeps=7)
    assert (user.dt, user.epsilon, user.substeps) == (0.002, 0.004, 7)
    assert math.isclose(user.h_over_eps, 0.002 / (7 * 0.004))
    sol = user.solve(random_feasible_problem(np.random.default_rng(0)))
    assert sol.iterations == 7


def test_loop_passes_its_dt_and_epsilon_unless_given():
    """The simulator builds the RNN with the run's dt and the scenario's ε; a user setting wins."""
    sim = forceqp.Simulation("circle", "rnn", dt=0.0005, duration=0.06)
    assert (sim.backend.dt, sim.backend.epsilon, sim.backend.substeps) == (0.0005, 0.002, 20)
    sim = forceqp.Simulation("circle", "rnn", settings={"epsilon": 0.004}, duration=0.06)
    assert (sim.backend.dt, sim.backend.epsilon, sim.backend.substeps) == (0.001, 0.004, 20)
    assert not hasattr(sim.backend, "bind_loop") and not hasattr(sim.backend, "set_state")


# ---------------------------------------------------------------------------------------
# Wind-up on infeasible steps and its remedies
# ---------------------------------------------------------------------------------------

def test_windup_without_remedy_bounded_with_leak_or_clamp():
    pr = random_infeasible_problem(np.random.default_rng(6), rows=6)
    plain = solvers.make("rnn")
    leak = solvers.make("rnn", lambda_leak=0.05)
    clamp = solvers.make("rnn", lambda_clamp=20.0)
    norms = {b: [] for b in ("plain", "leak", "clamp")}
    # sup over the box of ‖Aω − b‖∞: ε λ̇ = r − ℓλ keeps ‖λ‖∞ ≤ that / ℓ
    resid = float(np.max(np.abs(pr.b) + np.abs(pr.A) @ np.maximum(np.abs(pr.lb), np.abs(pr.ub))))
    for _ in range(2000):
        for key, backend in (("plain", plain), ("leak", leak), ("clamp", clamp)):
            sol = backend.solve(pr)
            assert np.all(np.isfinite(sol.x))
            assert np.all(sol.x >= pr.lb) and np.all(sol.x <= pr.ub)
            assert sol.status is Status.INACCURATE
            norms[key].append(sol.info["lambda_inf"])
    p, lk, c = (np.array(norms[k]) for k in ("plain", "leak", "clamp"))
    # without remedy λ grows without bound (linearly: the residual never vanishes)
    assert p[-1] > 1.8 * p[999] and p[-1] > 100.0
    # with the leak, ‖λ‖∞ ≤ max residual / leak and it has stopped growing
    assert lk.max() <= resid / 0.05 * (1 + 1e-9)
    assert abs(lk[-1] - lk[999]) < 1e-3 * lk[-1]
    # with the clamp, ‖λ‖∞ ≤ 20
    assert c.max() <= 20.0


def test_leak_fixed_point_is_the_relaxed_problem(reference):
    """With leak ℓ the fixed point solves min ωᵀω + ‖Jω − b‖²/ℓ over the box: the relaxed
    problem of forceqp.problem with ρ = 1/ℓ."""
    rng = np.random.default_rng(8)
    pr = well_conditioned(rng, 3, smin=0.3)
    leak = 1e-2
    rnn = solvers.make("rnn", lambda_leak=leak)
    for _ in range(2000):
        sol = rnn.solve(pr)
    relaxed = step_problem(pr.A, pr.b, pr.lb, pr.ub, relaxed=True, rho=1.0 / leak)
    assert np.max(np.abs(sol.x - reference.solve(relaxed).x[:7])) < 1e-6


# ---------------------------------------------------------------------------------------
# PJMI
# ---------------------------------------------------------------------------------------

def test_pjmi_equals_pinv_and_clip_stays_in_box():
    rng = np.random.default_rng(9)
    pj, pc = solvers.make("pjmi"), solvers.make("pjmi-clip")
    assert not pj.is_qp_solver and not pc.is_qp_solver
    seen = set()
    for k in range(30):
        rows = 6 if k % 2 else 3
        if k % 5 == 4:
            pr = random_infeasible_problem(rng, rows=rows)
        else:
            pr = random_feasible_problem(rng, rows=rows, active=k % 3 == 0)
        expected = np.linalg.pinv(pr.A) @ pr.b
        sol, clipped = pj.solve(pr), pc.solve(pr)
        assert np.max(np.abs(sol.x - expected)) < 1e-9 * (1 + np.max(np.abs(expected)))
        # multipliers of the equality-only QP: P x + Aᵀy = 0
        assert np.max(np.abs(pr.P @ sol.x + pr.A.T @ sol.y)) < 1e-8 * (1 + np.max(np.abs(sol.y)))
        tol = pj.check_tol
        inside = bool(np.all(expected >= pr.lb - tol) and np.all(expected <= pr.ub + tol))
        assert (sol.status is Status.OPTIMAL) == inside
        assert sol.info["box_violation"] == pytest.approx(max(0.0, np.max(pr.lb - sol.x), np.max(sol.x - pr.ub)))
        assert np.all(clipped.x >= pr.lb) and np.all(clipped.x <= pr.ub)
        assert np.max(np.abs(clipped.x - np.clip(expected, pr.lb, pr.ub))) < 1e-9
        assert (clipped.status is Status.OPTIMAL) == (clipped.info["eq_residual"] <= pc.check_tol)
        seen.add((sol.status, clipped.status))
    assert (Status.INACCURATE, Status.INACCURATE) in seen and (Status.OPTIMAL, Status.OPTIMAL) in seen


def test_pjmi_weighted_min_norm_for_diagonal_p():
    """General diagonal P: x = D^{-1/2}(A D^{-1/2})⁺ b, D = P/2 (relaxed variant: P = diag(2I, 2ρI))."""
    rng = np.random.default_rng(10)
    p = random_feasible_problem(rng, rows=6)
    relaxed = step_problem(p.A, p.b, p.lb, p.ub, relaxed=True, rho=10.0)
    d = np.diag(relaxed.P) / 2
    expected = (np.linalg.pinv(relaxed.A / np.sqrt(d)) @ relaxed.b) / np.sqrt(d)
    sol = solvers.make("pjmi").solve(relaxed)
    assert np.max(np.abs(sol.x - expected)) < 1e-10


# ---------------------------------------------------------------------------------------
# Robustness, settings, state
# ---------------------------------------------------------------------------------------

ALL = ("rnn", "rnn-converged", "pjmi", "pjmi-clip")


def singular_problems():
    rng = np.random.default_rng(12)
    base = random_feasible_problem(rng, rows=6)
    A0 = base.A.copy()
    A0[2] = 0.0  # zero row, b[2] ≠ 0: inconsistent
    A1 = base.A.copy()
    A1[1] = A1[0]  # two equal rows, b consistent with them
    b1 = base.b.copy()
    b1[1] = b1[0]
    A2 = base.A.copy()
    A2[1] = A2[0] * (1 + 1e-13)  # nearly equal rows, b inconsistent: a huge pseudo-inverse
    return [step_problem(A0, base.b, base.lb, base.ub), step_problem(A1, b1, base.lb, base.ub),
            step_problem(A2, base.b, base.lb, base.ub), step_problem(np.zeros((6, 7)), base.b, base.lb, base.ub)]


@pytest.mark.parametrize("name", ALL)
def test_singular_jacobian_never_raises(name):
    for pr in singular_problems():
        backend = solvers.make(name)
        for _ in range(50):
            sol = backend.solve(pr)
            assert np.all(np.isfinite(sol.x)) and sol.x.shape == (7,)
            assert sol.status is not Status.ERROR
    # pjmi on two equal rows is pinv's least-squares minimum-norm answer
    pr = singular_problems()[1]
    if name == "pjmi":
        assert np.max(np.abs(solvers.make(name).solve(pr).x - np.linalg.pinv(pr.A) @ pr.b)) < 1e-9


@pytest.mark.parametrize("name", ALL)
def test_bad_input_gives_error_status_not_exception(name):
    good = random_feasible_problem(np.random.default_rng(13), rows=6)
    backend = solvers.make(name)
    backend.solve(good)
    before = backend.state() if hasattr(backend, "state") else None
    nan_b = step_problem(good.A, good.b, good.lb, good.ub)
    nan_b.b[0] = np.nan
    full_p = step_problem(good.A, good.b, good.lb, good.ub)
    full_p.P[0, 1] = 0.1  # not symmetric (a symmetric positive-definite dense P is valid)
    wrong_shape = qpsolvers.Problem(good.P, good.q, None, None, good.A[:, :5], good.b, good.lb, good.ub)
    no_a = qpsolvers.Problem(good.P, good.q, None, None, None, good.b, good.lb, good.ub)
    # qpsolvers.Problem reshapes a 1-D A and a column b itself: set them after construction
    flat_a = step_problem(good.A[:1], good.b[:1], good.lb, good.ub)
    flat_a.A = good.A[0].copy()
    column_b = step_problem(good.A, good.b, good.lb, good.ub)
    column_b.b = good.b[:, None].copy()
    gap = step_problem(good.A, good.b, good.lb, good.ub)
    gap.lb[3] = gap.ub[3] + 1e-12  # lb > ub by a tiny gap: an empty box
    int_p = qpsolvers.Problem(np.eye(7, dtype=int) * 2, good.q, None, None, good.A, good.b, good.lb, good.ub)
    for pr in (nan_b, full_p, wrong_shape, no_a, flat_a, column_b, gap, int_p):
        sol = backend.solve(pr)
        assert sol.status is Status.ERROR and sol.info["error"], pr
        assert np.all(sol.x == 0.0)
    assert "lb > ub" in backend.solve(gap).info["error"]
    assert "A" in backend.solve(no_a).info["error"] and "b" in backend.solve(column_b).info["error"]
    if before is not None:  # a rejected problem leaves the network's state untouched
        after = backend.state()
        assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])


@pytest.mark.parametrize("name", ALL)
def test_unknown_setting_raises(name):
    with pytest.raises(SettingError, match="valid"):
        solvers.make(name, no_such_setting=1)


def test_bad_setting_values_raise():
    for kwargs in ({"integrator": "leapfrog"}, {"lambda_leak": -1.0}, {"substeps": 0},
                   {"epsilon": 0.0}, {"dt": -0.001}, {"dt": "inf"}, {"lambda_clamp": "nan"}):
        with pytest.raises(SettingError):
            solvers.make("rnn", **kwargs)
    with pytest.raises(SettingError):
        solvers.make("rnn-converged", tol=0.0)
    with pytest.raises(SettingError):
        solvers.make("pjmi", rcond=2.0)
    # CLI-style strings are coerced
    rnn = solvers.make("rnn", substeps="30", lambda_leak="0.5", lambda_clamp="inf")
    assert rnn.substeps == 30 and rnn.settings["lambda_leak"] == 0.5


@pytest.mark.parametrize("name", ["rnn", "rnn-converged"])
def test_reset_restores_initial_state(smooth_seq, name):
    seq = smooth_seq[:300]
    backend = solvers.make(name)
    first = np.array([s.x for s in run_sequence(backend, seq, 6)])
    assert np.any(backend.state()[1] != 0.0)
    backend.reset()
    x, lam = backend.state()
    assert np.all(x == 0.0) and np.all(lam == 0.0)
    second = np.array([s.x for s in run_sequence(backend, seq, 6)])
    assert np.array_equal(first, second)


def test_reset_with_omega0_starts_from_it():
    pr = random_feasible_problem(np.random.default_rng(14), rows=3)
    w0 = np.clip(np.full(7, 0.1), pr.lb, pr.ub)
    rnn = solvers.make("rnn")
    rnn.reset(w0)  # before the first solve: loaded when the first problem arrives
    a = rnn.solve(pr).x
    # one period from ω0 with λ = 0 differs from one from 0...
    assert not np.allclose(a, solvers.make("rnn").solve(pr).x)
    rnn.solve(pr)
    rnn.reset(w0)  # ...and reset(ω0) returns to it, λ = 0
    x, lam = rnn.state()
    assert np.array_equal(x, w0) and np.all(lam == 0.0)
    assert np.array_equal(rnn.solve(pr).x, a)
    rnn.reset()  # plain reset: back to 0
    x, lam = rnn.state()
    assert np.all(x == 0.0) and np.all(lam == 0.0)
    assert np.array_equal(rnn.solve(pr).x, solvers.make("rnn").solve(pr).x)
    # relaxed variant: the slack entries start at 0
    relaxed = step_problem(pr.A, pr.b, pr.lb, pr.ub, relaxed=True)
    rr = solvers.make("rnn")
    rr.reset(w0)
    rr.solve(relaxed)
    rr.reset(w0)
    x, lam = rr.state()
    assert x.shape == (10,) and np.array_equal(x[:7], w0) and np.all(x[7:] == 0.0)
    with pytest.raises(ValueError, match="finite"):
        rr.reset(np.full(7, np.nan))


def test_in_place_rewrites_are_seen(smooth_seq):
    """The loop rewrites one Problem's arrays in place: the backend must read them afresh
    (same answers as with a fresh Problem object per step)."""
    seq = smooth_seq[:200]
    a = np.array([s.x for s in run_sequence(solvers.make("rnn"), seq, 6)])
    rnn = solvers.make("rnn")
    b = np.array([rnn.solve(step_problem(J, bb, lb, ub)).x for J, bb, lb, ub in seq])
    assert np.array_equal(a, b)
