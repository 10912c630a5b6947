"""The reference's answers for one problem outside the loop, whatever P is (diagonal or dense):
its KKT certificate (:func:`kkt_certificate`) and its least-squares compromise
(:func:`least_squares_in_box`). They sit above both paths' modules, which import nothing from
here (the diagonal ones: :mod:`.certificate`, :mod:`.least_squares`; the dense one: :mod:`.dense`).
"""

from __future__ import annotations

import time

import numpy as np
import qpsolvers

from ..base import StepSolution, Status
from ..check import check_step_problem, invalid_problem, residuals
from .certificate import PARTS, kkt_residuals
from .dense import (NOT_PD_MESSAGE, cholesky_ok, compromise_dense, is_diagonal, kkt_residuals_dense,
                    make_dense_workspace)
from .least_squares import compromise
from .workspace import LAM, SOLVED, X, Z, make_workspace



def kkt_certificate(problem: qpsolvers.Problem, x: np.ndarray, y: np.ndarray | None,
                    z_box: np.ndarray | None) -> dict[str, float]:
    """The residuals of :data:`PARTS` of (3.10) at (x, y, z_box), and their ``max``.

    A diagonal P is taken through its diagonal (:func:`kkt_residuals`), any other P as a dense
    matrix (:func:`.dense.kkt_residuals_dense`, stationarity ‖P x + q + Aᵀy + z_box‖∞); a
    missing y (no equality rows), z_box, A or bound counts as zeros / no rows / ±∞.
    """
    P = problem.P.toarray() if hasattr(problem.P, "toarray") else np.asarray(problem.P, dtype=float)
    P = np.ascontiguousarray(P, dtype=float)
    d = np.ascontiguousarray(np.diagonal(P), dtype=float)
    diagonal = not np.count_nonzero(P - np.diag(d))
    x = np.ascontiguousarray(x, dtype=float)
    n = x.shape[0]
    q = np.zeros(n) if problem.q is None else np.ascontiguousarray(problem.q, dtype=float)
    if problem.A is None:
        A, b = np.zeros((0, n)), np.zeros(0)
    else:
        A = np.ascontiguousarray(problem.A, dtype=float).reshape(-1, n)
        b = np.ascontiguousarray(problem.b, dtype=float).reshape(-1)
    m = A.shape[0]
    y = np.zeros(m) if y is None else np.ascontiguousarray(y, dtype=float)
    z = np.zeros(n) if z_box is None else np.ascontiguousarray(z_box, dtype=float)
    lb = np.full(n, -np.inf) if problem.lb is None else np.ascontiguousarray(problem.lb, dtype=float)
    ub = np.full(n, np.inf) if problem.ub is None else np.ascontiguousarray(problem.ub, dtype=float)
    parts = np.zeros(len(PARTS))
    if diagonal:
        worst, _, _ = kkt_residuals(d, q, A, b, lb, ub, x, y, z, parts)
    else:
        worst, _, _ = kkt_residuals_dense(P, q, A, b, lb, ub, x, y, z, parts)
    out = {name: float(v) for name, v in zip(PARTS, parts)}
    out["max"] = float(worst)
    return out


def least_squares_in_box(problem: qpsolvers.Problem) -> StepSolution:
    """The lexicographic least-squares compromise of (3.10) (module docstring), the loop's
    fallback step; for a dense P the same two stages by :func:`.dense.compromise_dense`.

    Status ``optimal`` means stage 1 converged and stage 2 was solved to its KKT
    certificate (at b₂ = A x₁); y and z_box are the stage-2 multipliers. ``info`` holds
    ``stage1_residual`` (‖A x₁ − b‖∞), ``residual`` (‖A x − b‖∞), ``kkt`` (the stage-2
    certificate) and ``dual_scale`` (1 + ‖Aᵀy‖∞, the scale of its rounding). Bad input:
    :func:`forceqp.solvers.check.invalid_problem`.
    """
    t0 = time.perf_counter_ns()
    msg = check_step_problem(problem)
    if msg is not None:
        return invalid_problem(problem, msg)
    P, q, A, b, lb, ub = problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub
    m, n = A.shape
    ws = make_workspace(m, n, max_iter=100, tol=0.0, cert_tol=0.0, feas_tol=0.0,
                        check_tol=0.0, warm_start=False)
    args = tuple(np.ascontiguousarray(v) for v in (P, q, A, b, lb, ub))
    if is_diagonal(args[0]):
        code, it, r1, ok1, kkt = compromise(*args, 100, ws.vec, ws.mat)
    else:  # a dense P: the compromise of the dense path (its own PD check)
        dw = make_dense_workspace(m, n)
        if not (np.array_equal(args[0], args[0].T) and cholesky_ok(args[0], dw[1])):
            return invalid_problem(problem, NOT_PD_MESSAGE)
        code, it, r1, ok1, kkt = compromise_dense(*args, 100, ws.work, dw)
    x = ws.vec[X, :n].copy()
    y = ws.vec[LAM, :m].copy()
    z = ws.vec[Z, :n].copy()
    status = Status.OPTIMAL if (code == SOLVED and ok1) else Status.INACCURATE
    res = float(residuals(A, b, lb, ub, x)[0])
    scale = float(1.0 + np.max(np.abs(A.T @ y), initial=0.0))
    return StepSolution(x=x, status=status, iterations=int(it), y=y, z_box=z,
                        solve_ns=time.perf_counter_ns() - t0,
                        info={"stage1_residual": float(r1), "residual": res, "kkt": float(kkt),
                              "dual_scale": scale})
