"""The ``rnn`` backend's transient against an independent integration of (3.11a,b).

Oracle: scipy's ``solve_ivp`` (DOP853, rtol 1e-11, atol 1e-13; Radau cross-checks it) on the
chapter's network written out here,

    ε ω̇ = −ω + P_Ω(−Ĵᵀλ),      ε λ̇ = Ĵ ω − ẋ̂_r,                         (3.11a,b)

with P_Ω the box projection (``np.clip``), from ω = λ = 0, over several control periods whose
data are frozen within a period and change between periods (ẋ̂_r scaled per period), as in the
loop. For a general diagonal P and a linear term q the field is (*) of
:mod:`forceqp.solvers.rnn.network`: P_Ω(−D⁻¹(q/2 + Aᵀλ)), D = P/2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers
from scipy.integrate import solve_ivp

from forceqp import solvers
from forceqp.bench.problems import random_feasible_problem, random_infeasible_problem

EPS, DT, PERIODS = 0.002, 0.001, 8


def chapter_field(t, s, A, b, lb, ub, d, q):
    """(ω̇, λ̇) of (3.11a,b) (d = diag(P)/2 = 1 and q = 0 for the chapter's P = 2I)."""
    n = A.shape[1]
    w, lam = s[:n], s[n:]
    return np.concatenate([-w + np.clip(-(q / 2 + A.T @ lam) / d, lb, ub), A @ w - b]) / EPS


def problems():
    rng = np.random.default_rng(31)
    g = random_feasible_problem(rng, rows=3, active=True)
    general = qpsolvers.Problem(g.P * np.diag(rng.uniform(0.5, 2.0, 7)), 0.3 * rng.normal(size=7),
                                None, None, g.A, g.b, g.lb, g.ub)
    return {"inactive": random_feasible_problem(rng, rows=6),
            "active": random_feasible_problem(rng, rows=3, active=True),
            "infeasible": random_infeasible_problem(rng, rows=6),
            "general": general}


PROBLEMS = problems()


def period_data(pr, k):
    """The k-th period's problem: ẋ̂_r scaled by 1 + 0.3 sin k."""
    b = pr.b * (1.0 + 0.3 * math.sin(k))
    return qpsolvers.Problem(pr.P, pr.q, None, None, pr.A, b, pr.lb, pr.ub)


def exact_states(pr, method="DOP853"):
    """(ω, λ) at the end of each period, by solve_ivp."""
    n, m = pr.A.shape[1], pr.A.shape[0]
    d = np.diag(pr.P) / 2.0
    s = np.zeros(n + m)
    out = []
    for k in range(PERIODS):
        p = period_data(pr, k)
        r = solve_ivp(chapter_field, (0.0, DT), s, method=method, rtol=1e-11, atol=1e-13,
                      args=(p.A, p.b, p.lb, p.ub, d, p.q))
        assert r.success
        s = r.y[:, -1]
        out.append((s[:n].copy(), s[n:].copy()))
    return out


EXACT = {name: exact_states(pr) for name, pr in PROBLEMS.items()}


def worst_deviation(name, **settings):
    """max over periods of ‖ω − ω_exact‖∞ and ‖λ − λ_exact‖∞ for an rnn with ``settings``."""
    pr = PROBLEMS[name]
    rnn = solvers.make("rnn", dt=DT, epsilon=EPS, **settings)
    worst = 0.0
    for k, (w, lam) in enumerate(EXACT[name]):
        sol = rnn.solve(period_data(pr, k))
        x, l_state = rnn.state()
        assert np.array_equal(sol.x, x)
        worst = max(worst, np.max(np.abs(x - w)), np.max(np.abs(l_state - lam)))
    return worst


def test_oracle_is_converged():
    """Radau (implicit, another error estimator) agrees with DOP853 on the exact flow."""
    for name in ("active", "infeasible"):
        radau = exact_states(PROBLEMS[name], method="Radau")
        for (w, lam), (w2, lam2) in zip(EXACT[name], radau):
            assert np.max(np.abs(w - w2)) < 1e-9 and np.max(np.abs(lam - lam2)) < 1e-9


@pytest.mark.parametrize("name", sorted(PROBLEMS))
@pytest.mark.parametrize("integrator,substeps", [("expmid", 640), ("rk4", 160)])
def test_transient_follows_the_exact_network(name, integrator, substeps):
    """Fine sub-steps: the backend's (ω, λ) stay within 1e-6 of the exact flow of (3.11a,b)
    over 8 periods (measured: expmid/640 4e-8 to 1.1e-7, rk4/160 3e-12 to 4.5e-7 — the
    largest on the infeasible step, where bounds switch)."""
    assert worst_deviation(name, integrator=integrator, substeps=substeps) < 1e-6


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_default_scheme_is_second_order_and_close(name):
    """The default (expmid, h = ε/80) is within 1e-4 of the exact flow over the cold-start
    transient (measured 1.1e-5 to 5.1e-5), and 4× finer sub-steps cut the deviation ≥ 8×
    (second order: 16×; measured 15.8× to 24×)."""
    coarse = worst_deviation(name)
    fine = worst_deviation(name, substeps=160)
    assert coarse < 1e-4
    assert fine < coarse / 8.0, (coarse, fine)

