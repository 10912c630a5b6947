"""The dense path of the reference backend (:mod:`forceqp.solvers.reference.dense`).

Numpy twins of its kernels (the EQP of a working set by one dense KKT solve, the dual
active-set method, the dense certificate, stage 2 of the compromise), and the backend against
DAQP (``daqp.solve``) and scipy (HiGHS LP for feasibility, ``lsq_linear`` for stage 1,
SLSQP) on random dense SPD problems: condition 1 … 1e6 like an arm's mass matrix, active
bounds, infeasible steps, warm sequences of slowly varying problems, the Panda's mass matrix
along a path; the diagonal fast path bit for bit; bad P.
"""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from forceqp.bench import fuzz
from forceqp.solvers.base import Status
from forceqp.solvers.check import VALUE_MESSAGES
from forceqp.solvers.reference import ReferenceBackend, kkt_certificate, least_squares_in_box
from forceqp.solvers.reference import dense as D
from forceqp.solvers.reference.certificate import PARTS
from forceqp.solvers.reference.step import solve_step
from forceqp.solvers.reference.workspace import X, Y, Z, make_workspace
from forceqp.bench.problems import random_box, random_configuration, random_jacobian


# ---------------------------------------------------------------------------------------
# problems and oracles


def dense_problem(rng, n=None, m=None, cond=None, q_scale=None, shrink=None, box=None):
    """A random dense step problem: P = random_spd (condition 10^U(0, 6)), q, A (the iiwa's
    J for n = 7, Gaussian otherwise), box, b = A w0 with w0 = shrink · U(box)."""
    n = int(rng.integers(6, 14)) if n is None else n
    m = int(rng.choice([3, 6])) if m is None else m
    cond = 10.0 ** rng.uniform(0, 6) if cond is None else cond
    P = fuzz.random_spd(rng, n, cond, 10.0 ** rng.uniform(-2, 1))
    qs = rng.choice([0.0, 0.1, 1.0, 10.0]) if q_scale is None else q_scale
    q = qs * rng.standard_normal(n)
    if n == 7 and box is None:
        theta = random_configuration(rng)
        lb, ub = random_box(rng, theta)
        A = random_jacobian(rng, theta, m)
    else:
        A = rng.standard_normal((m, n))
        lb, ub = -rng.uniform(0.1, 2.0, n), rng.uniform(0.1, 2.0, n)
    s = rng.choice([0.3, 1.0, 1.5, 4.0]) if shrink is None else shrink
    w0 = rng.uniform(lb, ub) * s
    return qpsolvers.Problem(P, q, None, None, A, A @ w0, lb.copy(), ub.copy())


def daqp_solution(pr):
    """(x, y, z_box, flag) from daqp.solve (bounds, then the equality rows, sense 5)."""
    import daqp

    n, m = pr.q.shape[0], pr.A.shape[0]
    sense = np.concatenate([np.zeros(n), np.full(m, 5)]).astype(np.int32)
    x, _, flag, info = daqp.solve(pr.P.copy(), pr.q.copy(), pr.A.copy(), np.concatenate([pr.ub, pr.b]),
                                  np.concatenate([pr.lb, pr.b]), sense)
    lam = np.asarray(info["lam"], float)
    return np.asarray(x, float), lam[n:], lam[:n], int(flag)


def lp_residual(pr):
    """scipy HiGHS: min over the box of ‖A x − b‖∞ (fuzz.min_residual)."""
    return fuzz.min_residual(pr)


def rel_err(x, ref):
    return float(np.max(np.abs(x - ref)) / (1.0 + np.max(np.abs(ref))))


# ---------------------------------------------------------------------------------------
# numpy twins


def _pivots(S):
    """The pivot order and rank of the kernel's pivoted Cholesky factorisation of S (largest
    remaining Schur-complement diagonal first, stop at D.S_PIVOT_TOL · max diag S)."""
    m = S.shape[0]
    maxd = max(np.max(np.diag(S), initial=0.0), 0.0)
    chosen, rest = [], list(range(m))
    while rest:
        if chosen:
            C = S[np.ix_(chosen, chosen)]
            Sc = S[np.ix_(rest, rest)] - S[np.ix_(rest, chosen)] @ np.linalg.solve(C, S[np.ix_(chosen, rest)])
        else:
            Sc = S[np.ix_(rest, rest)]
        j = int(np.argmax(np.diag(Sc)))
        if not Sc[j, j] > D.S_PIVOT_TOL * maxd:
            break
        chosen.append(rest.pop(j))
    return chosen, rest


def eqp_twin(P, q, A, b, fix, fixv, nulls=None):
    """The EQP of the working set: one dense solve of its KKT system when A_F has full row
    rank, else the basic multiplier on the kernel's pivots and the consistency test; None when
    inconsistent (then ``nulls`` receives the kernel's null vectors of S)."""
    m = b.shape[0]
    F = fix == 0
    W = ~F
    x = np.where(W, fixv, 0.0)
    g = q[F] + P[np.ix_(F, W)] @ x[W]
    c = b - A[:, W] @ x[W]
    nf = int(F.sum())
    PFF, AF = P[np.ix_(F, F)], A[:, F]
    S = AF @ np.linalg.solve(PFF, AF.T) if nf else np.zeros((m, m))
    chosen, rest = _pivots(S)
    if not rest:
        K = np.block([[PFF, AF.T], [AF, np.zeros((m, m))]])
        sol = np.linalg.solve(K, np.concatenate([-g, c]))
        x[F], lam = sol[:nf], sol[nf:]
    else:
        lam = np.zeros(m)
        rhs = (AF @ np.linalg.solve(PFF, -g) if nf else np.zeros(m)) - c
        if chosen:
            lam[chosen] = np.linalg.solve(S[np.ix_(chosen, chosen)], rhs[chosen])
        xF = np.linalg.solve(PFF, -g - AF.T @ lam) if nf else np.zeros(0)
        scale = np.max(np.abs(c) + np.abs(AF) @ np.abs(xF), initial=0.0)
        if np.max(np.abs(AF @ xF - c)) > D.CONSISTENT_TOL * (1.0 + scale):
            if nulls is not None:
                nulls.clear()
                for j in rest:
                    w = np.zeros(m)
                    w[j] = 1.0
                    if chosen:
                        w[chosen] = -np.linalg.solve(S[np.ix_(chosen, chosen)], S[chosen, j])
                    nulls.append(w / np.max(np.abs(w)))
            return None
        x[F] = xF
    z = -(P @ x + q + A.T @ lam)
    z[F] = 0.0
    return x, lam, z


def dual_active_set_twin(P, q, A, b, lb, ub, fix, maxit=200):
    """The dual active-set method of the module docstring, in numpy on :func:`eqp_twin`;
    returns (code, x, λ, z, fix) with the kernel's codes."""
    n = q.shape[0]
    fix = fix.copy()
    fixv = np.where(fix == -1, lb, np.where(fix == 1, ub, 0.0))
    fixv[lb == ub] = lb[lb == ub]
    fix[lb == ub] = 2
    nulls: list[np.ndarray] = []
    sol = eqp_twin(P, q, A, b, fix, fixv)
    if sol is None:
        fix = np.where(lb == ub, 2.0, 0.0)
        sol = eqp_twin(P, q, A, b, fix, fixv)
        if sol is None:
            return D.DEGENERATE, None, None, None, fix
    x, lam, z = sol
    while True:  # dual feasibility of the warm set
        bad = [(-fix[i] * z[i], i) for i in range(n) if fix[i] in (1, -1) and -fix[i] * z[i] > 0]
        if not bad:
            break
        fix[max(bad)[1]] = 0
        x, lam, z = eqp_twin(P, q, A, b, fix, fixv)
    it = 0
    tol = D.PRIMAL_TOL
    while True:
        viol = np.where(fix == 0, np.maximum(np.where(lb - x > tol * (1 + abs(lb)), lb - x, 0),
                                             np.where(x - ub > tol * (1 + abs(ub)), x - ub, 0)), 0)
        if not np.any(viol > 0):
            return D.SOLVED, x, lam, z, fix
        p = int(np.argmax(viol))
        sig = 1.0 if x[p] > ub[p] else -1.0
        fix[p] = sig
        fixv[p] = ub[p] if sig > 0 else lb[p]
        while True:
            it += 1
            if it > maxit:
                return D.NOT_CONVERGED, x, lam, z, fix
            act = [i for i in range(n) if fix[i] in (1, -1) and i != p]
            sol = eqp_twin(P, q, A, b, fix, fixv, nulls)
            if sol is not None:
                xp, lp, zp = sol
                ts = [((fix[i] * z[i]) / (fix[i] * z[i] - fix[i] * zp[i]), i) for i in act if fix[i] * zp[i] < 0]
                t, jd = min(ts) if ts else (1.0, -1)
                if jd < 0 or t >= 1.0:
                    x, lam, z = xp, lp, zp
                    break
                x, lam, z = x + t * (xp - x), lam + t * (lp - lam), z + t * (zp - z)
            else:
                w = max(nulls, key=lambda v: abs(A[:, p] @ v))  # first of equals, as the kernel
                ap = A[:, p] @ w
                dz = sig * (A.T @ w) / ap
                ts = [((fix[i] * z[i]) / (-fix[i] * dz[i]), i) for i in act if fix[i] * dz[i] < 0]
                if not ts:
                    return D.INFEASIBLE, x, lam, z, fix
                t, jd = min(ts)
                lam = lam - t * sig * w / ap
                z = z + t * np.where(np.isin(np.arange(n), act), dz, 0.0)
                z[p] += t * sig
            fix[jd] = 0
            z[jd] = 0.0


def kkt_parts_twin(P, q, A, b, lb, ub, x, y, z):
    """The certificate's parts in numpy."""
    stat = np.max(np.abs(P @ x + q + A.T @ y + z))
    eq = np.max(np.abs(A @ x - b), initial=0.0)
    box = max(np.max(lb - x), np.max(x - ub), 0.0)
    dist_u = np.where(np.isinf(ub), 1.0, np.minimum(1.0, np.abs(ub - np.where(np.isinf(ub), 0, x))))
    dist_l = np.where(np.isinf(lb), 1.0, np.minimum(1.0, np.abs(np.where(np.isinf(lb), 0, x) - lb)))
    comp = max(np.max(np.where(z > 0, z * dist_u, 0.0)), np.max(np.where(z < 0, -z * dist_l, 0.0)))
    sign = max(np.max(np.where((z > 0) & np.isinf(ub), z, 0.0)), np.max(np.where((z < 0) & np.isinf(lb), -z, 0.0)))
    return np.array([stat, eq, box, comp, sign])


def _arrays(pr):
    return tuple(np.ascontiguousarray(v, dtype=float) for v in (pr.P, pr.q, pr.A, pr.b, pr.lb, pr.ub))


# ---------------------------------------------------------------------------------------
# kernels against their twins


def test_eqp_matches_its_twin_on_random_working_sets():
    rng = np.random.default_rng(1)
    done = 0
    for _ in range(300):
        pr = dense_problem(rng)
        P, q, A, b, lb, ub = _arrays(pr)
        n, m = q.shape[0], b.shape[0]
        fix = np.zeros(n)
        k = int(rng.integers(0, n - m + 1))
        idx = rng.choice(n, size=k, replace=False)
        fix[idx] = rng.choice([-1.0, 1.0], size=k)
        fixv = np.where(fix < 0, lb, ub)
        tw = eqp_twin(P, q, A, b, fix, fixv)
        if tw is None:
            continue
        dw = D.make_dense_workspace(m, n)
        x, lam, z = np.zeros(n), np.zeros(m), np.zeros(n)
        code = D.eqp(P, q, A, b, fix, fixv, x, lam, z, dw)
        assert code == D.EQP_OK
        assert rel_err(x, tw[0]) <= 1e-9 * max(1.0, np.linalg.cond(P) * 1e-6)
        assert rel_err(lam, tw[1]) <= 1e-7
        assert rel_err(z, tw[2]) <= 1e-7
        done += 1
    assert done >= 250


def test_eqp_reports_a_singular_working_set_with_its_null_vector():
    """m = 6, n = 7 with two bounds fixed: A_F has 5 columns, S has rank 5 = m − 1; the null
    vector w has A_Fᵀ w = 0 (the EQP is inconsistent: c = b − A_W v_W is not in range A_F)."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        pr = dense_problem(rng, n=7, m=6)
        P, q, A, b, lb, ub = _arrays(pr)
        fix = np.zeros(7)
        fix[:2] = [-1.0, 1.0]
        fixv = np.where(fix < 0, lb, ub)
        dw = D.make_dense_workspace(6, 7)
        code = D.eqp(P, q, A, b, fix, fixv, np.zeros(7), np.zeros(6), np.zeros(7), dw)
        assert code == D.EQP_SINGULAR
        assert dw[0, D.SCAL, 0] == 5
        w = dw[D.NULLS, 0, :6]
        assert np.max(np.abs(w)) == pytest.approx(1.0)
        assert np.max(np.abs(A[:, 2:].T @ w)) <= 1e-10 * np.abs(A).max()


def test_dual_active_set_matches_its_twin():
    rng = np.random.default_rng(3)
    codes = {}
    for t in range(200):
        pr = dense_problem(rng)
        P, q, A, b, lb, ub = _arrays(pr)
        n, m = q.shape[0], b.shape[0]
        warm = np.zeros(n)
        if t % 2:  # a random warm working set
            idx = rng.choice(n, size=int(rng.integers(0, 3)), replace=False)
            warm[idx] = rng.choice([-1.0, 1.0], size=len(idx))
        code_t, xt, lt, zt, fixt = dual_active_set_twin(P, q, A, b, lb, ub, warm)
        dw = D.make_dense_workspace(m, n)
        fix = dw[0, D.FIX, :n]
        fix[:] = warm
        x, lam, z = np.zeros(n), np.zeros(m), np.zeros(n)
        code, it = D.dual_active_set(P, q, A, b, lb, ub, x, lam, z, fix, 200, dw)
        assert code == code_t, (t, code, code_t)
        codes[code] = codes.get(code, 0) + 1
        if code == D.SOLVED:
            assert np.array_equal(fix, fixt), t
            assert rel_err(x, xt) <= 1e-8, t
            assert rel_err(z, zt) <= 1e-6, t
    assert codes.get(D.SOLVED, 0) >= 100 and codes.get(D.INFEASIBLE, 0) >= 20, codes


def test_dense_certificate_matches_its_twin():
    rng = np.random.default_rng(4)
    for _ in range(100):
        pr = dense_problem(rng)
        P, q, A, b, lb, ub = _arrays(pr)
        n, m = q.shape[0], b.shape[0]
        x = rng.uniform(lb - 0.1, ub + 0.1)
        x[: n // 3] = np.where(rng.random(n // 3) < 0.5, lb[: n // 3], ub[: n // 3])
        y = rng.standard_normal(m)
        z = rng.standard_normal(n) * (rng.random(n) < 0.5)
        if rng.random() < 0.3:
            ub[0] = np.inf
            lb[1] = -np.inf
        parts = np.zeros(len(PARTS))
        worst, dual_floor, primal_floor = D.kkt_residuals_dense(P, q, A, b, lb, ub, x, y, z, parts)
        tw = kkt_parts_twin(P, q, A, b, lb, ub, x, y, z)
        np.testing.assert_allclose(parts, tw, rtol=1e-12, atol=1e-14)
        assert worst == pytest.approx(tw.max(), rel=1e-12)
        assert dual_floor == pytest.approx(64 * np.finfo(float).eps * np.max(
            np.abs(P) @ np.abs(x) + np.abs(q) + np.abs(A.T) @ np.abs(y)), rel=1e-12)


def stage2_dense_twin(P, q, A, b, lb, ub, x1):
    """The numpy twin of stage2_dense: pin the clearly signed stage-1 coordinates, the dual
    active-set twin on b₂ = A x₁, the dual ray shift, the stage-2 acceptance; else the twin on
    the unpinned box; returns (code, x, λ, z, which of the two answered)."""
    n = q.shape[0]
    b2 = A @ x1
    r = b - b2
    rn = np.linalg.norm(r)
    lb2, ub2, pin = lb.copy(), ub.copy(), np.zeros(n)
    for i in range(n):
        if lb[i] < x1[i] < ub[i] or lb[i] == ub[i]:
            continue
        ai, thr = A[:, i] @ r, 1e-6 * np.linalg.norm(A[:, i]) * rn
        if x1[i] <= lb[i] and ai < -thr:
            lb2[i] = ub2[i] = lb[i]
            pin[i] = ai
        elif x1[i] >= ub[i] and ai > thr:
            lb2[i] = ub2[i] = ub[i]
            pin[i] = ai
    code, x, lam, z, _ = dual_active_set_twin(P, q, A, b2, lb2, ub2, np.zeros(n))
    if code == D.SOLVED:
        ts = [z[i] / -pin[i] for i in range(n) if pin[i] < 0 and z[i] > 0]
        ts += [-z[i] / pin[i] for i in range(n) if pin[i] > 0 and z[i] < 0]
        lam = lam - max(ts, default=0.0) * r
        z = np.where((lb < x) & (x < ub), 0.0, -(P @ x + q + A.T @ lam))
        parts = kkt_parts_twin(P, q, A, b2, lb, ub, x, lam, z)
        floor = 64 * np.finfo(float).eps * np.max(np.abs(P) @ np.abs(x) + np.abs(q) + np.abs(A.T) @ np.abs(lam))
        if parts.max() <= 1e-10 + floor and floor <= 1e-10:
            return D.SOLVED, x, lam, z, "pinned"
    code, x, lam, z, _ = dual_active_set_twin(P, q, A, b2, lb, ub, np.zeros(n))
    if code == D.SOLVED:
        return code, x, lam, z, "plain"
    return D.NOT_CONVERGED, x1, np.zeros(len(b)), np.zeros(n), "none"


def stage2_twin(P, q, A, b, lb, ub, x1):
    """Stage 2 of the compromise for a dense P: the QP on A x = A x₁ by DAQP (the oracle of
    the kernel's first, pinned attempt and of its fallback alike: the same minimiser)."""
    pr2 = qpsolvers.Problem(P, q, None, None, A, A @ x1, lb, ub)
    x, y, z, flag = daqp_solution(pr2)
    return x, flag


def test_stage2_dense_against_daqp_on_the_stage1_face():
    """Infeasible problems: stage 1 (bounded least squares, scipy lsq_linear's A x₁), then
    stage 2 = the QP on {A x = A x₁} ∩ box: the kernel is its numpy twin (code, x, λ, z), and
    SOLVED answers are DAQP's minimiser to 1e-7."""
    from scipy.optimize import lsq_linear

    from forceqp.solvers.reference.least_squares import bvls
    from forceqp.solvers.reference.workspace import N_INT, PATTERN, STAGE1_X

    rng = np.random.default_rng(5)
    solved = pinned = 0
    for _ in range(60):
        pr = dense_problem(rng, shrink=4.0)
        P, q, A, b, lb, ub = _arrays(pr)
        n, m = q.shape[0], b.shape[0]
        ws = make_workspace(m, n, max_iter=50, tol=1e-13, cert_tol=1e-10, feas_tol=1e-9, check_tol=1e-6,
                            warm_start=False)
        iw = np.empty((N_INT, n), dtype=np.int64)
        x1 = ws.vec[STAGE1_X]
        bvls(A, b, lb, ub, x1, 20 * n + 50, ws.vec[PATTERN], False, ws.vec, ws.mat, iw)
        x1 = x1[:n].copy()
        ls = lsq_linear(A, b, bounds=(lb, ub), tol=1e-14, lsmr_tol="auto", method="bvls")
        assert np.max(np.abs(A @ x1 - A @ ls.x)) <= 1e-8 * (1 + np.abs(b).max())
        if np.max(np.abs(A @ x1 - b)) <= 1e-6:
            continue
        dw = D.make_dense_workspace(m, n)
        x, lam, z = np.zeros(n), np.zeros(m), np.zeros(n)
        code, _ = D.stage2_dense(P, q, A, b, lb, ub, x1, x, lam, z, 60, dw)
        xt, flag = stage2_twin(P, q, A, b, lb, ub, x1)
        code_t, x_t, lam_t, z_t, how = stage2_dense_twin(P, q, A, b, lb, ub, x1)
        assert code == code_t
        assert rel_err(x, x_t) <= 1e-8
        if how == "pinned":  # moderate multipliers: the same ones (the dual ray's smallest t)
            assert rel_err(lam, lam_t) <= 1e-6 and rel_err(z, z_t) <= 1e-6
            pinned += 1
        if code == D.SOLVED:
            pr2 = qpsolvers.Problem(P, q, None, None, A, A @ x1, lb, ub)
            assert fuzz.kkt_violation(pr2, x, lam, z) <= 1e-9
            assert flag in (1, 2)
            assert rel_err(x, xt) <= 1e-7
            assert np.max(np.abs(A @ x - A @ x1)) <= 1e-9 * (1 + np.abs(b).max())
            solved += 1
        else:
            assert np.array_equal(x, x1)
    assert solved >= 30 and pinned >= 15, (solved, pinned)


# ---------------------------------------------------------------------------------------
# the backend


def test_backend_agrees_with_daqp_on_random_dense_problems():
    """Feasible (DAQP flag 1): optimal, 1e-8 of DAQP's x, its certificate and the plain-numpy
    KKT check; infeasible (DAQP −1): never optimal, ``infeasible`` exactly when the LP
    confirms r* > 1e-9."""
    rng = np.random.default_rng(6)
    be = ReferenceBackend()
    seen = {"feasible": 0, "infeasible": 0, "active": 0, "illcond": 0}
    for t in range(400):
        pr = dense_problem(rng)
        sol = be.solve(pr)
        x, y, z, flag = daqp_solution(pr)
        if flag in (1, 2):
            assert sol.status is Status.OPTIMAL, (t, sol.status, sol.info)
            assert rel_err(sol.x, x) <= 1e-8, (t, rel_err(sol.x, x))
            assert kkt_certificate(pr, sol.x, sol.y, sol.z_box)["max"] <= 1e-9
            assert fuzz.kkt_violation(pr, sol.x, sol.y, sol.z_box) <= 1e-10
            seen["feasible"] += 1
            seen["active"] += bool(np.any(sol.z_box != 0))
            seen["illcond"] += bool(np.linalg.cond(pr.P) > 1e4)
        else:
            assert sol.status is not Status.OPTIMAL
            r = lp_residual(pr)
            assert (sol.status is Status.INFEASIBLE) == (r > 1e-9), (t, r, sol.status)
            seen["infeasible"] += 1
    assert seen["feasible"] >= 150 and seen["infeasible"] >= 50 and seen["active"] >= 80
    assert seen["illcond"] >= 40, seen


def test_backend_against_scipy_slsqp_on_well_conditioned_problems():
    """An oracle outside DAQP: SLSQP's minimiser of the same objective (to its 1e-6), and the
    objective no better than the reference's."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(7)
    be = ReferenceBackend()
    done = 0
    for _ in range(40):
        pr = dense_problem(rng, cond=10.0, shrink=1.0)
        sol = be.solve(pr)
        if sol.status is not Status.OPTIMAL:
            continue
        f = lambda v: 0.5 * v @ pr.P @ v + pr.q @ v  # noqa: E731
        res = minimize(f, np.clip(np.zeros_like(pr.q), pr.lb, pr.ub), jac=lambda v: pr.P @ v + pr.q,
                       method="SLSQP", bounds=list(zip(pr.lb, pr.ub)),
                       constraints=[{"type": "eq", "fun": lambda v: pr.A @ v - pr.b, "jac": lambda v: pr.A}],
                       options={"ftol": 1e-15, "maxiter": 500})
        if not res.success or np.max(np.abs(pr.A @ res.x - pr.b)) > 1e-9:
            continue
        assert rel_err(sol.x, res.x) <= 1e-5
        assert f(sol.x) <= f(res.x) + 1e-9 * (1 + abs(f(res.x)))
        done += 1
    assert done >= 25


def test_ill_conditioned_mass_matrix_like_problems():
    """Condition 1e4 … 1e6 with active bounds: every feasible step optimal at 1e-8 of DAQP."""
    rng = np.random.default_rng(8)
    be = ReferenceBackend()
    n_ok = 0
    for _ in range(150):
        pr = dense_problem(rng, cond=10.0 ** rng.uniform(4, 6), shrink=1.5)
        sol = be.solve(pr)
        x, _, _, flag = daqp_solution(pr)
        if flag in (1, 2):
            assert sol.status is Status.OPTIMAL and rel_err(sol.x, x) <= 1e-8
            n_ok += 1
    assert n_ok >= 60


def test_warm_sequence_agrees_with_daqp_and_warm_start_saves_work():
    """A slowly varying sequence (fuzz.spd_sequence): every step DAQP solves is optimal and
    within 1e-8 (active bounds on most steps); the warm backend takes fewer active-set
    iterations than a cold one and gives the same answers (to 1e-9)."""
    seq = fuzz.spd_sequence(11, 600, n=9, m=3, cond=1e5)
    warm, cold = ReferenceBackend(), ReferenceBackend(warm_start=False)
    it_w = it_c = 0
    infeasible = 0
    active = 0
    for k in range(600):
        pr = qpsolvers.Problem(*(seq[key][k] for key in ("P", "q")), None, None,
                               *(seq[key][k] for key in ("A", "b", "lb", "ub")))
        sw, sc = warm.solve(pr), cold.solve(pr)
        x, _, _, flag = daqp_solution(pr)
        if flag in (1, 2):
            assert sw.status is Status.OPTIMAL and rel_err(sw.x, x) <= 1e-8, k
            assert rel_err(sw.x, sc.x) <= 1e-9
            it_w += sw.iterations
            it_c += sc.iterations
            active += int(np.count_nonzero(sw.z_box))
        else:
            assert sw.status is Status.INFEASIBLE and sc.status is Status.INFEASIBLE
            infeasible += 1
    assert active >= 600, active
    assert it_w < 0.5 * it_c, (it_w, it_c)


def test_panda_mass_matrix_along_a_path():
    """P = M(θ) of the shipped Panda (Pinocchio's CRBA) along a joint path, A = a Jacobian-
    like 6 × 7, q = κ M (θ − θ0): optimal and within 1e-8 of DAQP on every feasible step."""
    import pinocchio as pin

    from forceqp.plants.mujoco_model import configuration
    from forceqp.robots.registry import ROBOTS
    from forceqp.robots.urdf import UrdfRobot

    info = ROBOTS["panda"]
    model = UrdfRobot(info.path, info.end_effector).pinocchio_model()
    data = model.createData()
    rng = np.random.default_rng(9)
    theta0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    A0, A1 = rng.standard_normal((6, 7)), rng.standard_normal((6, 7))
    lb, ub = -np.full(7, 1.0), np.full(7, 1.0)
    be = ReferenceBackend()
    ok = 0
    for k in range(300):
        th = theta0 + 0.5 * np.sin(0.01 * k + np.arange(7))
        M = pin.crba(model, data, configuration(model, th))
        M = np.triu(M) + np.triu(M, 1).T
        A = A0 + 0.3 * np.sin(0.02 * k) * A1
        w = 0.9 * np.sin(0.03 * k + np.arange(7))
        pr = qpsolvers.Problem(M, 4.0 * M @ (th - theta0), None, None, A, A @ w, lb, ub)
        sol = be.solve(pr)
        x, _, _, flag = daqp_solution(pr)
        if flag in (1, 2):
            assert sol.status is Status.OPTIMAL and rel_err(sol.x, x) <= 1e-8, k
            ok += 1
        else:
            assert sol.status is not Status.OPTIMAL
    assert ok >= 150


def test_fixed_joints_leave_fewer_free_columns_than_rows():
    """m = 6, n = 7 with lb = ub on two or three joints (the fuzz's degenerate box): S of the
    cold working set is singular but the EQP consistent (b = A w0, w0 in the box): optimal
    and the oracle's x (DAQP, else the unique feasible point), certificate at 1e-10 + floor."""
    rng = np.random.default_rng(15)
    be = ReferenceBackend()
    for _ in range(40):
        pr = dense_problem(rng, n=7, m=6, shrink=1.0)
        k = int(rng.integers(2, 4))
        w0 = rng.uniform(pr.lb, pr.ub)
        fixed = rng.choice(7, size=k, replace=False)
        pr.lb[fixed] = pr.ub[fixed] = w0[fixed]
        pr.b = pr.A @ w0
        sol = be.solve(pr)
        assert sol.status is Status.OPTIMAL, sol.info
        x, _, _, flag = daqp_solution(pr)
        if flag in (1, 2):
            assert rel_err(sol.x, x) <= 1e-8
        else:  # a point: 6 equations, 7 − k unknowns
            assert rel_err(sol.x, w0) <= 1e-8
        assert fuzz.kkt_violation(pr, sol.x, sol.y, sol.z_box) <= 1e-9


def test_relaxed_dense_problem():
    """x = [ω; δ], P = diag(M, 2ρI) with M dense, A = [J, −I], δ unbounded: always feasible,
    optimal, within 1e-8 of DAQP."""
    rng = np.random.default_rng(10)
    be = ReferenceBackend()
    for _ in range(60):
        base = dense_problem(rng, n=7, m=int(rng.choice([3, 6])), shrink=3.0)
        m = base.A.shape[0]
        P = np.zeros((7 + m, 7 + m))
        P[:7, :7] = base.P
        P[7:, 7:] = 2e6 * np.eye(m)
        pr = qpsolvers.Problem(P, np.concatenate([base.q, np.zeros(m)]), None, None,
                               np.hstack([base.A, -np.eye(m)]), base.b,
                               np.concatenate([base.lb, np.full(m, -np.inf)]),
                               np.concatenate([base.ub, np.full(m, np.inf)]))
        sol = be.solve(pr)
        x, _, _, flag = daqp_solution(pr)
        assert flag in (1, 2) and sol.status is Status.OPTIMAL
        assert rel_err(sol.x, x) <= 1e-8


def test_least_squares_in_box_with_a_dense_p():
    """The loop's fallback step for a dense P: stage 1's A x₁ is scipy's lsq_linear A x, and
    x minimises the dense objective on {A x = A x₁} ∩ box (DAQP)."""
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(12)
    checked = 0
    for _ in range(40):
        pr = dense_problem(rng, shrink=4.0)
        sol = least_squares_in_box(pr)
        ls = lsq_linear(pr.A, pr.b, bounds=(pr.lb, pr.ub), tol=1e-14, method="bvls")
        assert np.max(np.abs(pr.A @ sol.x - pr.A @ ls.x)) <= 1e-7 * (1 + np.abs(pr.b).max())
        if sol.status is Status.OPTIMAL:
            xt, flag = stage2_twin(pr.P, pr.q, pr.A, pr.b, pr.lb, pr.ub, sol.x)
            assert flag in (1, 2) and rel_err(sol.x, xt) <= 1e-7
            checked += 1
    assert checked >= 20


# ---------------------------------------------------------------------------------------
# dispatch, bad input


def test_diagonal_p_takes_the_diagonal_kernel_bit_for_bit():
    """P = 2I, q = 0 (and a general diagonal P): the backend's answers are the diagonal
    kernel's (step.solve_step on its own workspace), bit for bit, over a warm sequence."""
    rng = np.random.default_rng(13)
    be = ReferenceBackend()
    ws = make_workspace(6, 7, max_iter=50, tol=1e-13, cert_tol=1e-10, feas_tol=1e-9,
                        check_tol=be.check_tol, warm_start=True)
    for k in range(200):
        pr = dense_problem(rng, n=7, m=6, shrink=float(rng.choice([0.5, 1.5, 4.0])))
        pr.P = 2.0 * np.eye(7) if k % 2 else np.diag(rng.uniform(0.5, 3.0, 7))
        pr.q = np.zeros(7) if k % 2 else rng.standard_normal(7)
        sol = be.solve(pr)
        code = solve_step(*_arrays(pr), ws.work)
        assert np.array_equal(sol.x, ws.vec[X, :7]) and np.array_equal(sol.y, ws.vec[Y, :6])
        assert np.array_equal(sol.z_box, ws.vec[Z, :7])
        assert sol.status is {0: Status.OPTIMAL, 1: Status.INFEASIBLE, 2: Status.INACCURATE}[code]


def test_bad_dense_p_is_a_clear_error():
    rng = np.random.default_rng(14)
    be = ReferenceBackend()
    pr = dense_problem(rng, n=7, m=3)
    indefinite = pr.P.copy()
    w, V = np.linalg.eigh(indefinite)
    w[0] = -1.0
    cases = {"indefinite": (V * w) @ V.T, "asymmetric": pr.P + np.triu(np.full((7, 7), 0.1), 1),
             "nan": np.where(np.eye(7) == 1, pr.P, np.nan)}
    cases["indefinite"] = 0.5 * (cases["indefinite"] + cases["indefinite"].T)
    for name, P in cases.items():
        bad = qpsolvers.Problem(P, pr.q, None, None, pr.A, pr.b, pr.lb, pr.ub)
        sol = be.solve(bad)
        assert sol.status is Status.ERROR and sol.info["error"], name
        assert np.array_equal(sol.x, np.zeros(7))
        if name == "indefinite":
            assert sol.info["error"] == VALUE_MESSAGES[1]  # the one message of every backend
            assert least_squares_in_box(bad).status is Status.ERROR
    # the backend recovers: the next good problem is solved
    sol = be.solve(pr)
    x, _, _, flag = daqp_solution(pr)
    assert flag != 1 or (sol.status is Status.OPTIMAL and rel_err(sol.x, x) <= 1e-8)
