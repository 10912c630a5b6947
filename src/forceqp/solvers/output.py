"""What a QP-solver backend does with its solver's answer before the loop sees it.

The input side of the solver boundary is :mod:`.check` (one check of the step problem (3.10),
one error constructor). This module is the output side, shared by every QP-solver backend
(``osqp``, ``proxqp``, ``clarabel``, ``qpsolvers:<name>``) so that each classifies its answer
the same way and no backend imports another backend's module:

- :func:`judge` — the loop's own feasibility check of a claimed solution: a claimed
  ``optimal`` whose ‖A x − b‖∞ or box violation max(0, lb − x, x − ub)∞ exceeds the profile's
  check tolerance (:data:`.base.CHECK_TOL`) becomes ``inaccurate``; x is always finite.
  It is a *feasibility* check: a feasible but suboptimal x claimed optimal stays ``optimal``
  (the solver's own answer, visible as such in the trace).
- :func:`confirm_infeasible` — an ``infeasible`` verdict is reported only when the reference's
  least-squares stage confirms it: r* = min over the box of ‖A x − b‖∞ above the reference's
  feasibility tolerance ``feas_tol`` (the same test the reference applies to call a step
  infeasible). An unconfirmed verdict becomes ``inaccurate`` (the loop falls back either way;
  the trace no longer says ``infeasible`` about a feasible step).
- :func:`finite_or_none` — a solver's dual vector kept only when it has the right size and is
  finite.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import qpsolvers
from scipy.optimize import linprog

from .base import Status
from .check import residuals
from .reference import ReferenceBackend, least_squares_in_box

#: Used when the reference backend does not declare a ``feas_tol`` setting.
FEAS_TOL_FALLBACK = 1e-9


def judge(
    problem: qpsolvers.Problem,
    x: np.ndarray | None,
    status: Status,
    check_tol: float,
    info: dict[str, Any],
) -> tuple[np.ndarray, Status]:
    """The loop's own check of a QP backend's output, applied after the native status.

    Records ``info["eq_residual"]`` = ‖A x − b‖∞ and ``info["box_violation"]`` =
    max(0, lb − x, x − ub)∞. A claimed ``optimal`` is downgraded to ``inaccurate`` (with
    ``info["downgraded"]`` saying why) when either exceeds ``check_tol`` or when x is not
    finite. A non-finite (or missing) x is always replaced by zeros so that x is finite.
    The problem must have passed :func:`.check.check_step_problem`.
    """
    n = int(problem.q.shape[0])
    if x is None and status is not Status.OPTIMAL:
        return np.zeros(n), status
    if x is None or np.shape(x) != (n,) or not np.isfinite(x).all():
        info["nonfinite_x"] = True
        if status is Status.OPTIMAL:
            status = Status.INACCURATE
            info["downgraded"] = "solver claimed optimal with a non-finite or missing x"
        return np.zeros(n), status
    x = np.array(x, dtype=float)  # own copy: native buffers may be reused by the solver
    res, viol = residuals(problem.A, problem.b, problem.lb, problem.ub, x)
    info["eq_residual"] = res
    info["box_violation"] = viol
    if status is Status.OPTIMAL and max(res, viol) > check_tol:
        status = Status.INACCURATE
        info["downgraded"] = (
            f"solver claimed optimal but eq_residual={res:.3g}, box_violation={viol:.3g} "
            f"> check_tol={check_tol:.3g}"
        )
    return x, status


def finite_or_none(v: Any, size: int) -> np.ndarray | None:
    """A copy of v as a float array of length ``size`` when it is that and finite, else None."""
    if v is None:
        return None
    v = np.asarray(v, dtype=float)
    if v.shape != (size,) or not np.all(np.isfinite(v)):
        return None
    return v.copy()


_FEAS_TOL: list[float] = []


def reference_feas_tol() -> float:
    """The reference backend's ``feas_tol`` (its default setting), looked up once."""
    if not _FEAS_TOL:
        tol = ReferenceBackend.SETTINGS.get("feas_tol", FEAS_TOL_FALLBACK)
        _FEAS_TOL.append(float(tol))
    return _FEAS_TOL[0]


def lp_infeasible(problem: qpsolvers.Problem) -> bool:
    """True when scipy's HiGHS LP finds {A x = b, lb ≤ x ≤ ub} empty (its own tolerances)."""
    bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None)
              for lo, hi in zip(problem.lb, problem.ub)]
    res = linprog(np.zeros(problem.q.shape[0]), A_eq=problem.A, b_eq=problem.b, bounds=bounds,
                  method="highs")
    return res.status == 2


def confirm_infeasible(problem: qpsolvers.Problem, info: dict[str, Any], solver: str) -> bool:
    """True when the step problem is infeasible by the reference's least-squares stage.

    Stage 1 of :func:`forceqp.solvers.reference.least_squares_in_box` gives x₁ in the box with
    r₁ = ‖A x₁ − b‖∞ ≥ r* = min_{lb ≤ x ≤ ub} ‖A x − b‖∞ (= r* when it converged;
    ``info["stage1_residual"]``). r₁ ≤ ``feas_tol`` (the reference's) proves the problem
    feasible: not confirmed. r₁ > ``feas_tol`` confirms the verdict when the least-squares
    stage converged; when it did not, r₁ only bounds r* from above, and an LP (scipy HiGHS)
    must find the set empty too. Writes ``info["stage1_residual"]``, ``info["confirm_ns"]``
    (the check's time, not part of ``solve_ns``), ``info["infeasible_by"]`` when confirmed
    and ``info["unconfirmed_infeasible"]`` with the reason when not.
    """
    t0 = time.perf_counter_ns()
    feas_tol = reference_feas_tol()
    confirmed = False
    try:
        ls = least_squares_in_box(problem)
        r1 = ls.info.get("stage1_residual")
        if r1 is None or not np.isfinite(r1):
            reason = f"least-squares stage gave no residual (status {ls.status})"
        elif r1 <= feas_tol:
            reason = (f"min over the box of ‖Ax − b‖∞ = {r1:.3g} ≤ feas_tol = {feas_tol:.3g}: "
                      "the problem is feasible")
        elif ls.status is Status.OPTIMAL:
            confirmed = True
            info["infeasible_by"] = "least-squares stage"
        elif lp_infeasible(problem):
            confirmed = True
            info["infeasible_by"] = "least-squares stage (not converged) and LP"
        else:
            reason = (f"least-squares stage did not converge (status {ls.status}, "
                      f"‖Ax₁ − b‖∞ = {r1:.3g}) and the LP finds the problem feasible")
        if r1 is not None:
            info["stage1_residual"] = float(r1)
    except Exception as exc:  # pragma: no cover - neither check raises on checked input
        reason = f"confirmation failed: {type(exc).__name__}: {exc}"
    info["confirm_ns"] = time.perf_counter_ns() - t0
    if not confirmed:
        info["unconfirmed_infeasible"] = f"{solver} reported infeasible; not confirmed: {reason}"
    return confirmed


def infeasible_or_inaccurate(problem: qpsolvers.Problem, info: dict[str, Any], solver: str) -> Status:
    """``infeasible`` when :func:`confirm_infeasible` confirms the solver's verdict, else
    ``inaccurate`` (x is then not usable: the solver produced no solution)."""
    return Status.INFEASIBLE if confirm_infeasible(problem, info, solver) else Status.INACCURATE
