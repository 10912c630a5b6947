"""The RNN backends on the general step problem: a dense symmetric positive definite P and q.

The network for a dense P is (**) of :mod:`forceqp.solvers.rnn.network`, written out here with
numpy and nothing imported from forceqp.solvers.rnn:

    ε ẋ = −x + x̃,   x̃ = P_Ω(x − S(P x + q + 2Aᵀλ)),   ε λ̇ = G(A x̃ − b − ℓλ),
    S = diag(s), s_i = 1/(ρ̄ P_ii), ρ̄ = max_i Σ_j |P_ij| / √(P_ii P_jj),
    G = (2 A S Aᵀ + δI)⁻¹, δ = 1e-12·max(tr/m, 1).

Oracles: DAQP (through qpsolvers, tight tolerances) for the KKT point; the numpy twins of the
four integrators; scipy's solve_ivp for the exact flow; the Lyapunov function
V = ½ δxᵀS⁻¹δx + δλᵀG⁻¹δλ of the network's docstring; and, for P = 2I and diagonal P, a digest of
the backends' answers recorded with the code before the generalisation (commit 23b2a3b).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
import qpsolvers
from scipy.integrate import solve_ivp

import forceqp
from forceqp import solvers

# ---------------------------------------------------------------------------------------
# problems
# ---------------------------------------------------------------------------------------


def random_spd(rng: np.random.Generator, n: int, cond: float) -> np.ndarray:
    """A dense SPD matrix with eigenvalues geometric in [1/cond, 1] (times a random scale) and
    unequal diagonal entries (a mass matrix's look: joints of very different inertia)."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    C = (Q * np.geomspace(1.0, 1.0 / cond, n)) @ Q.T
    d = np.sqrt(rng.uniform(0.05, 3.0, n))
    P = d[:, None] * C * d[None, :]
    return 0.5 * (P + P.T)


def panda_mass_matrix(theta: np.ndarray) -> np.ndarray:
    """M(θ) of the shipped Panda URDF (Pinocchio's CRBA), symmetrised."""
    import pinocchio as pin

    urdf = Path(forceqp.__file__).parent / "robots" / "data" / "panda.urdf"
    model = pin.buildModelFromUrdf(str(urdf))
    M = pin.crba(model, model.createData(), theta)[:7, :7]
    return np.triu(M) + np.triu(M, 1).T


def dense_problem(rng: np.random.Generator, m: int, active: bool, P: np.ndarray | None = None,
                  cond: float = 30.0) -> qpsolvers.Problem:
    """min ½xᵀPx + qᵀx s.t. Ax = b, lb ≤ x ≤ ub with a dense P, feasible by construction
    (b = A w₀, w₀ in the box; ``active``: w₀ large with entries on their bounds)."""
    n = 7
    if P is None:
        P = random_spd(rng, n, cond)
    A = rng.normal(size=(m, n)) * 0.5
    lb, ub = -rng.uniform(0.3, 1.5, n), rng.uniform(0.3, 1.5, n)
    if active:
        w0 = rng.uniform(lb, ub)
        idx = rng.choice(n, size=2, replace=False)
        w0[idx] = np.where(rng.random(2) < 0.5, lb[idx], ub[idx])
    else:
        w0 = rng.uniform(lb, ub) * 0.3
    q = 0.2 * rng.normal(size=n)
    return qpsolvers.Problem(P, q, None, None, A, A @ w0, lb, ub)


def kkt(pr: qpsolvers.Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DAQP's (x, y, z_box) of the problem (base convention P x + q + Aᵀy + z = 0)."""
    sol = qpsolvers.solve_problem(pr, solver="daqp", primal_tol=1e-13, dual_tol=1e-13)
    assert sol.found
    assert np.max(np.abs(pr.P @ sol.x + pr.q + pr.A.T @ sol.y + sol.z_box)) < 1e-10
    return sol.x, sol.y, sol.z_box


def dense_problems() -> dict[str, qpsolvers.Problem]:
    rng = np.random.default_rng(20261218)
    out = {}
    for k in range(3):
        out[f"inactive-{k}"] = dense_problem(rng, 6 - 3 * (k % 2), active=False,
                                             cond=10.0 ** (1 + k))
        out[f"active-{k}"] = dense_problem(rng, 3, active=True, cond=10.0 ** (1 + k))
    theta = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.8])
    out["panda-mass"] = dense_problem(rng, 3, active=True, P=panda_mass_matrix(theta))
    return out


PROBLEMS = dense_problems()
KKT = {name: kkt(pr) for name, pr in PROBLEMS.items()}


# ---------------------------------------------------------------------------------------
# the twins of (**)
# ---------------------------------------------------------------------------------------


def metric(P: np.ndarray) -> np.ndarray:
    """s of S = diag(s): 1/(ρ̄ P_ii), ρ̄ the Gershgorin bound of the Jacobi-scaled P."""
    d = np.diag(P)
    rho = np.max(np.sum(np.abs(P) / np.sqrt(np.outer(d, d)), axis=1))
    return 1.0 / (rho * d)


def gain_inverse(pr, s):
    """G⁻¹ = 2 A S Aᵀ + δI."""
    K = 2.0 * (pr.A * s) @ pr.A.T
    m = K.shape[0]
    return K + 1e-12 * max(np.trace(K) / m, 1.0) * np.eye(m)


def xtilde(pr, s, x, lam):
    return np.clip(x - s * (pr.P @ x + pr.q + 2.0 * pr.A.T @ lam), pr.lb, pr.ub)


def phi(z: float) -> float:
    return -math.expm1(-z) / z if z > 0 else 1.0


def hull(x_new, x_old, pr):
    return np.clip(x_new, np.minimum(x_old, pr.lb), np.maximum(x_old, pr.ub))


def clamp(lam, c):
    return np.clip(lam, -c, c) if 0 < c < np.inf else lam


def rate(pr, xt, lam, leak):
    """G(A x̃ − b − ℓλ), s read from the problem's P."""
    return np.linalg.solve(gain_inverse(pr, metric(pr.P)), pr.A @ xt - pr.b - leak * lam)


def field(pr, s, x, lam, leak):
    xt = xtilde(pr, s, x, lam)
    return xt - x, rate(pr, xt, lam, leak)


def twin_exp_euler(pr, s, x, lam, nsub, r, leak=0.0, c=np.inf):
    for _ in range(nsub):
        xt = xtilde(pr, s, x, lam)
        x = hull(xt + (x - xt) * math.exp(-r), x, pr)
        lam = clamp(lam + r * phi(leak * r) * rate(pr, xt, lam, leak), c)
    return x, lam


def twin_exp_midpoint(pr, s, x, lam, nsub, r, leak=0.0, c=np.inf):
    for _ in range(nsub):
        xt = xtilde(pr, s, x, lam)
        x_half = xt + (x - xt) * math.exp(-r / 2)
        lam_half = clamp(lam + (r / 2) * phi(leak * r / 2) * rate(pr, xt, lam, leak), c)
        xt = xtilde(pr, s, x_half, lam_half)
        x = hull(xt + (x - xt) * math.exp(-r), x, pr)
        lam = clamp(lam + r * phi(leak * r) * rate(pr, xt, lam, leak), c)
    return x, lam


def twin_euler(pr, s, x, lam, nsub, r, leak=0.0, c=np.inf):
    for _ in range(nsub):
        fx, fl = field(pr, s, x, lam, leak)
        x, lam = hull(x + r * fx, x, pr), clamp(lam + r * fl, c)
    return x, lam


def twin_rk4(pr, s, x, lam, nsub, r, leak=0.0, c=np.inf):
    for _ in range(nsub):
        k1 = field(pr, s, x, lam, leak)
        k2 = field(pr, s, x + r / 2 * k1[0], lam + r / 2 * k1[1], leak)
        k3 = field(pr, s, x + r / 2 * k2[0], lam + r / 2 * k2[1], leak)
        k4 = field(pr, s, x + r * k3[0], lam + r * k3[1], leak)
        x_new = x + r / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        lam = clamp(lam + r / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]), c)
        x = hull(x_new, x, pr)
    return x, lam


TWINS = {"expmid": twin_exp_midpoint, "expeuler": twin_exp_euler, "euler": twin_euler,
         "rk4": twin_rk4}
REMEDIES = {"none": {}, "leak": {"lambda_leak": 0.05}, "clamp": {"lambda_clamp": 0.2}}


def lyapunov(pr, s, x, lam, x_star, lam_star) -> float:
    """V = ½ δxᵀS⁻¹δx + δλᵀG⁻¹δλ (the network docstring's Lyapunov function)."""
    dx, dl = x - x_star, lam - lam_star
    return 0.5 * float(dx @ (dx / s)) + float(dl @ gain_inverse(pr, s) @ dl)


def close(a, b, tol=1e-12):
    return np.max(np.abs(a - b)) <= tol * (1.0 + np.max(np.abs(b)))


# ---------------------------------------------------------------------------------------
# tests
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("remedy", sorted(REMEDIES))
@pytest.mark.parametrize("integrator", sorted(TWINS))
@pytest.mark.parametrize("case", ["inactive-0", "active-1", "panda-mass"])
def test_dense_integrator_equals_its_numpy_twin(case, integrator, remedy):
    pr = PROBLEMS[case]
    settings = REMEDIES[remedy]
    rnn = solvers.make("rnn", integrator=integrator, **settings)
    leak = settings.get("lambda_leak", 0.0)
    c = settings.get("lambda_clamp", np.inf)
    s = metric(pr.P)
    x, lam = np.zeros(7), np.zeros(pr.A.shape[0])
    for period in range(6):
        sol = rnn.solve(pr)
        assert sol.info["network"] == "dense"
        x, lam = TWINS[integrator](pr, s, x, lam, rnn.substeps, rnn.h_over_eps, leak, c)
        got_x, got_lam = rnn.state()
        assert close(got_x, x) and close(got_lam, lam), (period, np.max(np.abs(got_x - x)))
        assert np.array_equal(sol.x, got_x)
        assert close(sol.y, 2 * lam)
        assert close(sol.z_box, -(pr.P @ x + pr.q + pr.A.T @ (2 * lam)), 1e-11)
        assert sol.info["stationarity"] == pytest.approx(
            np.max(np.abs(x - xtilde(pr, s, x, lam))), rel=1e-9, abs=1e-14)
    assert np.max(np.abs(x)) > 1e-3  # the state moved


def test_dense_transient_follows_the_exact_network():
    """Fine sub-steps of the default scheme stay within 1e-6 of solve_ivp's flow of (**) over
    8 periods whose b changes between periods."""
    eps, dt = 0.002, 0.001
    for name in ("active-0", "panda-mass"):
        pr = PROBLEMS[name]
        s = metric(pr.P)
        n, m = 7, pr.A.shape[0]
        rnn = solvers.make("rnn", dt=dt, epsilon=eps, substeps=640)
        state = np.zeros(n + m)
        worst = 0.0
        for k in range(8):
            p = qpsolvers.Problem(pr.P, pr.q, None, None, pr.A, pr.b * (1 + 0.3 * math.sin(k)),
                                  pr.lb, pr.ub)

            def f(t, u, p=p):
                fx, fl = field(p, s, u[:n], u[n:], 0.0)
                return np.concatenate([fx, fl]) / eps

            r = solve_ivp(f, (0.0, dt), state, method="DOP853", rtol=1e-11, atol=1e-13)
            assert r.success
            state = r.y[:, -1]
            rnn.solve(p)
            x, lam = rnn.state()
            worst = max(worst, np.max(np.abs(x - state[:n])), np.max(np.abs(lam - state[n:])))
        assert worst < 1e-6, (name, worst)
        assert np.max(np.abs(state)) > 1e-2


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_rnn_converged_equals_daqp_on_dense_problems(name):
    pr = PROBLEMS[name]
    x_star, y_star, z_star = KKT[name]
    sol = solvers.make("rnn-converged", profile="high").solve(pr)
    assert sol.status is solvers.Status.OPTIMAL, sol.info
    assert sol.info["network"] == "dense"
    assert np.max(np.abs(sol.x - x_star)) < 1e-8
    scale = 1.0 + np.max(np.abs(y_star))
    assert np.max(np.abs(sol.y - y_star)) < 1e-7 * scale
    assert np.max(np.abs(sol.z_box - z_star)) < 1e-7 * scale


def test_rnn_converged_default_tol_and_warm_start_on_a_moving_dense_problem():
    """The default profile (tol 1e-8 on the residuals) on a sequence of dense problems whose b
    moves: every step optimal, within 1e-6 of DAQP, and the warm start takes fewer sub-steps
    than the cold first step on average."""
    base = PROBLEMS["active-2"]
    backend = solvers.make("rnn-converged")
    iterations = []
    for k in range(12):
        pr = qpsolvers.Problem(base.P, base.q, None, None, base.A,
                               base.b * (1.0 + 0.05 * math.sin(0.4 * k)), base.lb, base.ub)
        sol = backend.solve(pr)
        assert sol.status is solvers.Status.OPTIMAL
        assert np.max(np.abs(sol.x - kkt(pr)[0])) < 1e-6
        iterations.append(sol.iterations)
    assert np.mean(iterations[1:]) < iterations[0]


@pytest.mark.parametrize("name", ["inactive-0", "active-0", "active-1", "panda-mass"])
def test_plain_rnn_equilibrium_is_the_kkt_point(name):
    """Held data: the network's state reaches DAQP's KKT point (x*, λ* = y*/2) — the documented
    lag is the transient; the equilibrium itself is exact (to 1e-9 after 6 s)."""
    pr = PROBLEMS[name]
    x_star, y_star, _ = KKT[name]
    rnn = solvers.make("rnn")
    for _ in range(6000):
        sol = rnn.solve(pr)
    x, lam = rnn.state()
    assert np.max(np.abs(x - x_star)) < 1e-9
    assert np.max(np.abs(lam - y_star / 2)) < 1e-8 * (1 + np.max(np.abs(y_star)))
    assert sol.status is solvers.Status.OPTIMAL


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_lyapunov_function_decreases_along_the_trajectory(name):
    """V = ½ δxᵀS⁻¹δx + δλᵀG⁻¹δλ about DAQP's KKT point never increases from one control period to
    the next of the default rnn (rounding allowance 1e-12 V₀), and falls by 10× within 3 s."""
    pr = PROBLEMS[name]
    x_star, y_star, _ = KKT[name]
    s = metric(pr.P)
    rnn = solvers.make("rnn")
    v = [lyapunov(pr, s, np.zeros(7), np.zeros(pr.A.shape[0]), x_star, y_star / 2)]
    for _ in range(3000):
        rnn.solve(pr)
        v.append(lyapunov(pr, s, *rnn.state(), x_star, y_star / 2))
    v = np.array(v)
    assert np.all(np.diff(v) <= 1e-12 * v[0]), np.max(np.diff(v))
    assert v[-1] < 0.1 * v[0]


def test_lyapunov_derivative_is_negative_off_the_kkt_point():
    """The theorem behind (**), at random states (inside and outside the box): dV/dt along the
    field, ε V̇ = δxᵀS⁻¹ẋ_τ + 2δλᵀG⁻¹λ̇_τ, is ≤ −c(‖δx‖² + ‖x̃ − x‖²) with c = λ_min of the
    docstring's quadratic form [[P, P/2], [P/2, S⁻¹]] (> 0)."""
    rng = np.random.default_rng(7)
    for name in sorted(PROBLEMS):
        pr = PROBLEMS[name]
        x_star, y_star, _ = KKT[name]
        s = metric(pr.P)
        Q = np.block([[pr.P, pr.P / 2], [pr.P / 2, np.diag(1 / s)]])
        c = np.linalg.eigvalsh(Q)[0]
        assert c > 0
        for _ in range(200):
            x = x_star + rng.normal(size=7) * rng.uniform(0.01, 2.0)
            lam = y_star / 2 + rng.normal(size=pr.A.shape[0]) * rng.uniform(0.01, 5.0)
            fx, fl = field(pr, s, x, lam, 0.0)
            dv = (x - x_star) @ (fx / s) + 2 * (lam - y_star / 2) @ gain_inverse(pr, s) @ fl
            bound = -c * (np.sum((x - x_star) ** 2) + np.sum(fx ** 2))
            assert dv <= bound + 1e-9 * (1 + abs(bound)), (name, dv, bound)


# ---------------------------------------------------------------------------------------
# P = 2I and diagonal P: today's code path, bit for bit
# ---------------------------------------------------------------------------------------


def _sequence(seed: int, m: int, steps: int = 15):
    rng = np.random.default_rng(seed)
    A0 = rng.normal(size=(m, 7)) * 0.4
    lb0, ub0 = -rng.uniform(0.2, 1.5, 7), rng.uniform(0.2, 1.5, 7)
    w = rng.uniform(lb0, ub0)
    out = []
    for k in range(steps):
        A = A0 + 0.02 * np.sin(0.3 * k) * np.ones_like(A0)
        scale = 3.0 if k in (6, 7) else 0.6 + 0.3 * np.cos(0.5 * k)  # two infeasible steps
        shift = 0.05 * np.sin(0.2 * k)
        out.append((A, A @ (scale * w), lb0 + shift, ub0 + shift))
    return out


_DIAGONAL_CONFIGS = [("rnn", {"integrator": i}, None) for i in ("expmid", "expeuler", "euler",
                                                                  "rk4")] + [
    ("rnn", {"lambda_leak": 0.05}, None),
    ("rnn", {"lambda_clamp": 0.2, "project_state": True}, None),
    ("rnn", {}, np.linspace(1.0, 3.0, 7)),
    ("rnn-converged", {}, None),
    ("rnn-converged", {"precondition": False, "max_substeps": 500}, None),
    ("rnn-converged", {}, np.linspace(1.0, 3.0, 7)),
]

#: sha256 of every answer (x, y, z_box, status, iterations) of the configurations above,
#: recorded with the code of commit 23b2a3b (before the dense network and the packed workspace)
_DIAGONAL_DIGEST = "8a6740448983408103517dec82bf1e49dcb9ea73431ccea71739b4fcf6f8ceb9"


def test_diagonal_p_answers_are_unchanged_bit_for_bit():
    """P = 2I, q = 0 (the chapter's) and a diagonal P with q, through every integrator, both
    wind-up remedies, project_state and both converged variants, over sequences with infeasible
    steps: the answers hash to the digest recorded before the generalisation."""
    h = hashlib.sha256()
    for name, settings, diag in _DIAGONAL_CONFIGS:
        for m, seed in ((3, 1), (6, 2)):
            backend = solvers.make(name, **settings)
            for A, b, lb, ub in _sequence(seed, m):
                P = np.diag(diag) if diag is not None else 2.0 * np.eye(7)
                q = np.zeros(7) if diag is None else 0.1 * np.arange(7.0)
                sol = backend.solve(qpsolvers.Problem(P, q, None, None, A, b, lb, ub))
                assert sol.info.get("network", "chapter") == "chapter"
                h.update(np.concatenate([sol.x, sol.y, sol.z_box]).tobytes())
                h.update(f"{sol.status.value}{sol.iterations}".encode())
    assert h.hexdigest() == _DIAGONAL_DIGEST
