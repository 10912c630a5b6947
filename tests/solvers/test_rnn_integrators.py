"""Plain-numpy twins of the RNN's integrators, and the compiled kernels against them.

Each twin below is the scheme's formula written out with numpy, no numba and nothing imported
from forceqp.solvers.rnn: the network (*) of (3.11a,b)

    ε ẋ = −x + π(λ),   π(λ) = P_Ω(−D⁻¹(q/2 + Aᵀλ)),   D = P/2,
    ε λ̇ = A x − b − ℓλ,

advanced over ``nsub`` sub-steps of r = h/ε, x clipped to its box hull after each sub-step,
λ clamped to [−c, c] when a clamp is set. The compiled backends must agree with the twins to
~1e-12 on fixed problems (several periods, inactive and active bounds, an infeasible step, a
general diagonal P with a linear term, the leak and the clamp).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers

from forceqp import solvers
from forceqp.control.problem import step_problem
from forceqp.bench.problems import random_feasible_problem, random_infeasible_problem


# ---------------------------------------------------------------------------------------
# the twins
# ---------------------------------------------------------------------------------------

def phi(z: float) -> float:
    """(1 − e^{−z})/z, with φ(0) = 1."""
    return -math.expm1(-z) / z if z > 0 else 1.0


def projection(pr, lam):
    """π(λ) = P_Ω(−D⁻¹(q/2 + Aᵀλ)), D = P/2."""
    d = np.diag(pr.P) / 2.0
    return np.clip(-(pr.q / 2.0 + pr.A.T @ lam) / d, pr.lb, pr.ub)


def lam_rate(pr, x, lam, leak):
    return pr.A @ x - pr.b - leak * lam


def hull(x_new, x_old, pr):
    return np.clip(x_new, np.minimum(x_old, pr.lb), np.maximum(x_old, pr.ub))


def clamp(lam, c):
    return np.clip(lam, -c, c) if 0 < c < np.inf else lam


def twin_exp_euler(pr, x, lam, nsub, r, leak=0.0, c=np.inf):
    """π frozen at the sub-step's start; x follows the exact flow towards it, λ integrates
    the rate at x's mean over the sub-step, with the leak's exact factor φ(ℓr)."""
    for _ in range(nsub):
        p = projection(pr, lam)
        x_mean = p + (x - p) * phi(r)
        x_new = hull(p + (x - p) * math.exp(-r), x, pr)
        lam = clamp(lam + r * phi(leak * r) * lam_rate(pr, x_mean, lam, leak), c)
        x = x_new
    return x, lam


def twin_exp_midpoint(pr, x, lam, nsub, r, leak=0.0, c=np.inf):
    """Predict λ at the midpoint along the flow towards π(λ), then take the exact flow towards
    π(λ_½) over the whole sub-step."""
    for _ in range(nsub):
        p = projection(pr, lam)
        x_mean = p + (x - p) * phi(r / 2)
        lam_half = clamp(lam + (r / 2) * phi(leak * r / 2) * lam_rate(pr, x_mean, lam, leak), c)
        p = projection(pr, lam_half)
        x_mean = p + (x - p) * phi(r)
        x_new = hull(p + (x - p) * math.exp(-r), x, pr)
        lam = clamp(lam + r * phi(leak * r) * lam_rate(pr, x_mean, lam, leak), c)
        x = x_new
    return x, lam


def field(pr, x, lam, leak):
    """(ε ẋ, ε λ̇) of (*)."""
    return projection(pr, lam) - x, lam_rate(pr, x, lam, leak)


def twin_euler(pr, x, lam, nsub, r, leak=0.0, c=np.inf):
    for _ in range(nsub):
        fx, fl = field(pr, x, lam, leak)
        x, lam = hull(x + r * fx, x, pr), clamp(lam + r * fl, c)
    return x, lam


def twin_rk4(pr, x, lam, nsub, r, leak=0.0, c=np.inf):
    for _ in range(nsub):
        k1 = field(pr, x, lam, leak)
        k2 = field(pr, x + r / 2 * k1[0], lam + r / 2 * k1[1], leak)
        k3 = field(pr, x + r / 2 * k2[0], lam + r / 2 * k2[1], leak)
        k4 = field(pr, x + r * k3[0], lam + r * k3[1], leak)
        x_new = x + r / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        lam = clamp(lam + r / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]), c)
        x = hull(x_new, x, pr)
    return x, lam


TWINS = {"expmid": twin_exp_midpoint, "expeuler": twin_exp_euler, "euler": twin_euler,
         "rk4": twin_rk4}


def twin_converge(pr, tol, max_sub=20000, dtau=1.0, check_every=5):
    """rnn-converged from a cold start: x ← π + (x − π)e^{−Δτ} (box hull), then
    λ ← λ + Δτ M(Ax − b), M = (A D⁻¹ Aᵀ + δI)⁻¹; stop when max(‖Ax − b‖∞, box violation,
    ‖x − π(λ)‖∞) ≤ tol at a check. Returns x, λ, sub-steps."""
    m = pr.A.shape[0]
    K = pr.A @ np.diag(2.0 / np.diag(pr.P)) @ pr.A.T
    K += 1e-12 * max(np.trace(K) / m, 1.0) * np.eye(m)
    M = np.linalg.inv(K)
    x, lam = np.zeros(pr.A.shape[1]), np.zeros(m)
    for it in range(1, max_sub + 1):
        p = projection(pr, lam)
        x = hull(p + (x - p) * math.exp(-dtau), x, pr)
        res = pr.A @ x - pr.b
        lam = lam + dtau * (M @ res)
        if it % check_every == 0:
            worst = max(np.max(np.abs(res)), np.max(np.abs(x - projection(pr, lam))),
                        np.max(pr.lb - x), np.max(x - pr.ub))
            if worst <= tol:
                return x, lam, it
    raise AssertionError("twin did not converge")


# ---------------------------------------------------------------------------------------
# fixed problems
# ---------------------------------------------------------------------------------------

def fixed_problems():
    """Feasible (inactive and active bounds, 6 and 3 rows), infeasible, and a general diagonal
    P with a linear term; each with b scaled so the state moves over a few periods."""
    rng = np.random.default_rng(20261214)
    inactive = random_feasible_problem(rng, rows=6)
    active = random_feasible_problem(rng, rows=3, active=True)
    infeasible = random_infeasible_problem(rng, rows=6)
    g = random_feasible_problem(rng, rows=3, active=True)
    general = qpsolvers.Problem(g.P * np.diag(rng.uniform(0.5, 2.0, 7)), 0.3 * rng.normal(size=7),
                                None, None, g.A, g.b, g.lb, g.ub)
    relaxed = step_problem(inactive.A, inactive.b, inactive.lb, inactive.ub, relaxed=True, rho=50.0)
    return {"inactive": inactive, "active": active, "infeasible": infeasible, "general": general,
            "relaxed": relaxed}


PROBLEMS = fixed_problems()
REMEDIES = {"none": {}, "leak": {"lambda_leak": 0.05}, "clamp": {"lambda_clamp": 0.2}}


def close(a, b, tol=1e-12):
    return np.max(np.abs(a - b)) <= tol * (1.0 + np.max(np.abs(b)))


@pytest.mark.parametrize("remedy", sorted(REMEDIES))
@pytest.mark.parametrize("integrator", sorted(TWINS))
@pytest.mark.parametrize("case", sorted(PROBLEMS))
def test_compiled_integrator_equals_its_numpy_twin(case, integrator, remedy):
    pr = PROBLEMS[case]
    settings = REMEDIES[remedy]
    rnn = solvers.make("rnn", integrator=integrator, **settings)
    leak = settings.get("lambda_leak", 0.0)
    c = settings.get("lambda_clamp", np.inf)
    x, lam = np.zeros(pr.A.shape[1]), np.zeros(pr.A.shape[0])
    for period in range(6):
        sol = rnn.solve(pr)
        x, lam = TWINS[integrator](pr, x, lam, rnn.substeps, rnn.h_over_eps, leak, c)
        got_x, got_lam = rnn.state()
        assert close(got_x, x) and close(got_lam, lam), (period, np.max(np.abs(got_x - x)))
        assert np.array_equal(sol.x, got_x)
        # the returned duals are the base convention's: y = 2λ, z = −(Px + q + Aᵀy)
        assert close(sol.y, 2 * lam)
        assert close(sol.z_box, -(pr.P @ x + pr.q + pr.A.T @ (2 * lam)), 1e-11)
    assert np.max(np.abs(x)) > 1e-3  # the state moved


def test_twins_match_on_a_moving_problem_with_project_state():
    """Data changing every period (b and the box), the carried state clipped into each new box
    first (``project_state``): the compiled default scheme stays on its twin."""
    base = PROBLEMS["active"]
    rnn = solvers.make("rnn", project_state=True, substeps=13)
    x, lam = np.zeros(7), np.zeros(3)
    for k in range(20):
        s, shift = 1.0 + 0.5 * math.sin(0.7 * k), 0.05 * math.sin(1.3 * k)
        pr = step_problem(base.A, s * base.b, base.lb + shift, base.ub + shift)
        rnn.solve(pr)
        x, lam = twin_exp_midpoint(pr, np.clip(x, pr.lb, pr.ub), lam, 13, rnn.h_over_eps)
        got_x, got_lam = rnn.state()
        assert close(got_x, x) and close(got_lam, lam), k


@pytest.mark.parametrize("case", ["inactive", "active", "general"])
def test_converged_kernel_equals_its_numpy_twin(case):
    pr = PROBLEMS[case]
    backend = solvers.make("rnn-converged", profile="high")
    sol = backend.solve(pr)
    x, lam, iterations = twin_converge(pr, backend.settings["tol"])
    assert sol.status is solvers.Status.OPTIMAL
    assert abs(sol.iterations - iterations) <= 5  # the same schedule (rounding may move a check)
    assert np.max(np.abs(sol.x - x)) < 1e-9
    assert np.max(np.abs(sol.y - 2 * lam)) < 1e-7 * (1 + np.max(np.abs(sol.y)))


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_box_hull_holds_a_step_longer_than_epsilon(integrator):
    """h = 2.5ε (one sub-step per period, ε = 0.4 ms): Euler's and RK4's updates are no longer
    convex combinations and overshoot the box; the hull clip must keep x in
    [min(x_old, lb), max(x_old, ub)], as the twin does."""
    pr = PROBLEMS["active"]
    rnn = solvers.make("rnn", integrator=integrator, substeps=1, epsilon=0.0004)
    assert rnn.h_over_eps == pytest.approx(2.5)
    x, lam = np.zeros(7), np.zeros(3)
    clipped = 0
    for _ in range(6):
        rnn.solve(pr)
        fx, _ = field(pr, x, lam, 0.0)
        clipped += int(np.any((x + 2.5 * fx < pr.lb) | (x + 2.5 * fx > pr.ub)))
        x, lam = TWINS[integrator](pr, x, lam, 1, 2.5)
        got_x, got_lam = rnn.state()
        assert close(got_x, x) and close(got_lam, lam)
        assert np.all(got_x >= pr.lb) and np.all(got_x <= pr.ub)
    assert clipped > 0  # the unclipped Euler step would have left the box
