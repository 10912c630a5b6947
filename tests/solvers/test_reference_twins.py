"""Plain-numpy twins of the reference backend's compiled kernels, and their agreement.

The twins below are the math of :mod:`forceqp.solvers.reference` written for reading:

- :func:`dual_newton_twin`: the semismooth Newton method on A x(λ) = b, x(λ) = clip(−P⁻¹(q +
  Aᵀλ), lb, ub) (D1), Newton matrix M = A_F P_F⁻¹ A_Fᵀ on the free set (D2) with the same
  regularisation μ = 1e-13·max diag M and one refinement step, and the exact line search
  over the sorted breakpoints of the piecewise-linear φ'(t);
- :func:`bvls_twin` (stage 1): the primal active-set bounded least squares with numpy's
  minimum-norm ``lstsq`` free-set steps;
- :func:`stage2_twin` (stage 2 in closed form): x_F = x₁_F − P_F^{-1/2}(I − Π)c with Π the
  orthogonal projector on range((A_F P_F^{-1/2})ᵀ), computed by ``pinv``.

The compiled kernels must agree with them to ~1e-12 on random problems.
"""

from __future__ import annotations

import numpy as np
import pytest

from forceqp.bench import problems as testing
from forceqp.control.problem import step_problem
from forceqp.solvers.reference import least_squares
from forceqp.solvers.reference.dual_newton import dual_newton
from forceqp.solvers.reference.workspace import N_INT, make_workspace


def dual_newton_twin(d, q, A, b, lb, ub, lam, maxit=50, tol=1e-13):
    """(λ, x, iterations) of the Newton iteration (module docstring), in numpy."""
    lam = lam.astype(float).copy()
    tol = tol * (1.0 + np.max(np.abs(b), initial=0.0))
    for it in range(maxit + 1):
        u = -(q + A.T @ lam) / d
        x = np.clip(u, lb, ub)
        F = A @ x - b
        if np.max(np.abs(F), initial=0.0) <= tol:
            return lam, x, it
        if it == maxit:
            break
        free = (lb < u) & (u < ub)
        M = (A[:, free] / d[free]) @ A[:, free].T
        mu = 1e-13 * np.max(np.diag(M)) if np.max(np.diag(M), initial=0.0) > 0 else 1.0
        Mr = M + mu * np.eye(len(b))
        s = np.linalg.solve(Mr, F)
        s = s + np.linalg.solve(Mr, F - M @ s)
        # exact line search: φ'(t) = wᵀ clip(u − t v) − sᵀb, decreasing, piecewise linear
        w = A.T @ s
        v = w / d
        with np.errstate(divide="ignore", invalid="ignore"):
            cand = np.concatenate([(u - lb) / v, (u - ub) / v])
        breaks = np.sort(cand[(cand > 0) & np.isfinite(cand)])
        dphi = lambda t: w @ np.clip(u - t * v, lb, ub) - s @ b  # noqa: E731
        t_prev, dp_prev, t_star = 0.0, s @ F, None
        assert dp_prev > 0
        for t in breaks:
            if t <= t_prev:
                continue
            dp = dphi(t)
            if dp <= 0:
                t_star = t_prev + dp_prev * (t - t_prev) / (dp_prev - dp)
                break
            t_prev, dp_prev = t, dp
        if t_star is None:
            tt = 2 * t_prev + 1
            inside = (lb < u - tt * v) & (u - tt * v < ub)
            slope = w[inside] @ v[inside]
            assert slope > 0, "dual ray: the equality misses the box"
            t_star = t_prev + dp_prev / slope
        lam = lam + t_star * s
    raise AssertionError("no convergence")


def bvls_twin(A, b, lb, ub, maxit=200):
    """Stage 1: a minimiser of ‖A x − b‖² over the box (primal active set, numpy lstsq)."""
    n = A.shape[1]
    x = np.clip(np.zeros(n), lb, ub)
    anorm = np.linalg.norm(A, axis=0)
    free = (lb < x) & (x < ub) & (anorm > 0)
    for _ in range(maxit):
        r = b - A @ x
        if free.any():
            p = np.linalg.lstsq(A[:, free], r, rcond=1e-12)[0]
            idx = np.flatnonzero(free)
            with np.errstate(divide="ignore", invalid="ignore"):
                steps = np.where(p > 0, (ub[idx] - x[idx]) / p, np.where(p < 0, (lb[idx] - x[idx]) / p, np.inf))
            j = int(np.argmin(steps))
            alpha = max(0.0, min(1.0, steps[j]))
            x[idx] = np.clip(x[idx] + alpha * p, lb[idx], ub[idx])
            if steps[j] < 1.0:
                i = idx[j]
                x[i] = ub[i] if p[j] > 0 else lb[i]
                free[i] = False
                continue
            r = b - A @ x
        g = -A.T @ r
        thr = 1e-11 * anorm * np.linalg.norm(r) + 1e-300
        viol = np.where((x <= lb) & (g < -thr), -g, np.where((x >= ub) & (g > thr), g, 0.0)) / np.where(anorm > 0, anorm, 1)
        viol[free | ~(lb < ub) | (anorm == 0)] = 0.0
        if viol.max() <= 0:
            return x
        free[int(np.argmax(viol))] = True
    raise AssertionError("stage 1 twin: no convergence")


def stage2_twin(d, q, A, lb, ub, x1):
    """Stage 2 in closed form with stage 1's bound set kept (the generic case)."""
    x = x1.copy()
    F = (lb < x1) & (x1 < ub)
    s = np.sqrt(d[F])
    At = A[:, F] / s
    c = s * x1[F] + q[F] / s
    proj = np.linalg.pinv(At) @ (At @ c)  # projection of c on range(Ãᵀ)
    x[F] = x1[F] - (c - proj) / s
    return x


def _workspace(m, n):
    return make_workspace(m, n, max_iter=50, tol=1e-13, cert_tol=1e-10, feas_tol=1e-9,
                          check_tol=1e-4, warm_start=True)


@pytest.mark.parametrize("rows", [3, 6])
def test_dual_newton_agrees_with_its_numpy_twin(rows: int) -> None:
    """Compiled dual Newton vs the twin on 200 random feasible problems (general diagonal P,
    q ≠ 0, half with active bounds), cold and from a random λ: x to 1e-12 (relative to 1 + ‖x‖) and, where it is unique (A_F of
    full row rank), λ to 1e-14·cond(M) relative to 1 + ‖λ‖."""
    rng = np.random.default_rng(100 + rows)
    worst_x = worst_lam = 0.0
    unique = 0
    for k in range(200):
        pr = testing.random_feasible_problem(rng, rows, active=bool(k % 2))
        m, n = pr.A.shape
        d = rng.uniform(0.5, 4.0, n)
        q = 0.3 * rng.normal(size=n)
        lam0 = np.zeros(m) if k % 3 else rng.normal(size=m)
        lam_t, x_t, _ = dual_newton_twin(d, q, pr.A, pr.b, pr.lb, pr.ub, lam0)
        ws = _workspace(m, n)
        lam, x, u = lam0.copy(), np.empty(n), np.empty(n)
        code, _ = dual_newton(d, q, pr.A, pr.b, pr.lb, pr.ub, lam, x, u, 50, 1e-13 * (1 + np.abs(pr.b).max()),
                              lam, 0.0, ws.vec, ws.mat)
        assert code == 0
        worst_x = max(worst_x, float(np.max(np.abs(x - x_t)) / (1 + np.max(np.abs(x_t)))))
        free = (pr.lb < x_t) & (x_t < pr.ub)
        if free.sum() >= m:  # λ unique: the error of λ is the conditioning of M times rounding
            cond = np.linalg.cond((pr.A[:, free] / d[free]) @ pr.A[:, free].T)
            unique += 1
            err = float(np.max(np.abs(lam - lam_t)) / (1 + np.max(np.abs(lam_t))))
            worst_lam = max(worst_lam, err / (1e-14 * cond))
    assert worst_x <= 1e-12, worst_x
    assert worst_lam <= 1.0, worst_lam
    assert unique >= 50, unique


def _inconsistent_rows(rng, rows):
    """Infeasible with a face of stage-1 minimisers: a feasible problem plus a copy of one row
    with its right-hand side moved by 1 (A x₁ unique, x₁ not: stage 2 picks among them)."""
    pr = testing.random_feasible_problem(rng, rows, active=bool(rng.integers(2)))
    A = np.vstack([pr.A, pr.A[0]])
    return step_problem(A, np.append(pr.b, pr.b[0] + 1.0), pr.lb, pr.ub)


@pytest.mark.parametrize("rows", [3, 6])
def test_least_squares_stage_agrees_with_its_numpy_twin(rows: int) -> None:
    """Stage 1 and the closed-form stage 2, compiled vs twin, on 150 infeasible problems (half
    with a face of stage-1 minimisers), general diagonal P and q ≠ 0: A x₁ to 1e-12 (x₁ too
    where it is unique), the closed-form stage 2 from the same x₁ to 1e-12."""
    rng = np.random.default_rng(200 + rows)
    worst1 = worst2 = 0.0
    closed = moved = 0
    for k in range(150):
        pr = testing.random_infeasible_problem(rng, rows) if k % 2 else _inconsistent_rows(rng, rows)
        m, n = pr.A.shape
        d = rng.uniform(0.5, 4.0, n)
        q = 0.3 * rng.normal(size=n)
        ws = _workspace(m, n)
        iw = np.zeros((N_INT, n), dtype=np.int64)
        x1 = np.empty(n)
        it = least_squares.bvls(pr.A, pr.b, pr.lb, pr.ub, x1, 20 * n + 50, np.zeros(n), False, ws.vec, ws.mat, iw)
        assert it >= 0
        x1_t = bvls_twin(pr.A, pr.b, pr.lb, pr.ub)
        worst1 = max(worst1, float(np.max(np.abs(pr.A @ x1 - pr.A @ x1_t))))
        free = (pr.lb < x1_t) & (x1_t < pr.ub)
        if np.linalg.matrix_rank(pr.A[:, free]) == free.sum():  # x₁ unique
            worst1 = max(worst1, float(np.max(np.abs(x1 - x1_t))))
        lam, xs, z = np.zeros(m), np.empty(n), np.empty(n)
        if least_squares.stage2_closed_form(d, q, pr.A, pr.b, pr.lb, pr.ub, x1, lam, xs, z, ws.vec, ws.mat, iw):
            closed += 1
            moved += bool(np.max(np.abs(xs - x1)) > 1e-6)
            worst2 = max(worst2, float(np.max(np.abs(xs - stage2_twin(d, q, pr.A, pr.lb, pr.ub, x1)))))
    assert worst1 <= 1e-12, worst1
    assert worst2 <= 1e-12, worst2
    assert closed >= 100 and moved >= 30, (closed, moved)
