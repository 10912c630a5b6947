"""Any qpsolvers solver as a backend: ``qpsolvers:<solver>`` (the path mink users know).

Each step calls ``qpsolvers.solve_problem(problem, solver=<solver>, **kwargs)`` on the step
problem (3.10) (or its relaxed variant), i.e. ``min ½ xᵀPx + qᵀx  s.t.  A x = b,
lb ≤ x ≤ ub`` with P = 2I, A = J(θ, â), b = ẋ̂_r. There is **no persistence** on this path:
qpsolvers converts the problem and builds a fresh native solver object on every call, and
nothing is warm-started (most of its solvers ignore ``initvals``). That per-call overhead is
the point of comparison with the native backends (:mod:`.osqp_`, :mod:`.proxqp`,
:mod:`.clarabel_`); through qpsolvers, OSQP and Clarabel take more than 1 ms per call on
these 7-variable problems.

Settings are forwarded to the solver as keyword arguments. For the solvers listed below the
valid keyword names are known and anything else raises :class:`~forceqp.errors.SettingError`;
for any other installed solver the settings are passed through unchecked (a CLI string value
is parsed as bool/int/float when it looks like one).

Profiles (``default`` = the solver's own defaults, nothing passed; ``high`` as qpbenchmark's
high-accuracy settings, absolute tolerance 1e-9, relative 0, polishing where it exists):

=========  ======================================================================
solver     ``high`` sets
=========  ======================================================================
daqp       primal_tol=1e-9 (dual_tol keeps its tighter 1e-12 default)
quadprog   nothing (exact dual active-set method, no tolerances)
piqp       eps_abs=1e-9, eps_rel=0, eps_duality_gap_abs=1e-9, eps_duality_gap_rel=0
highs      primal_feasibility_tolerance=1e-9, dual_feasibility_tolerance=1e-9
osqp       eps_abs=1e-9, eps_rel=0, polishing=True, max_iter=20000 (as backend ``osqp``)
clarabel   tol_gap_abs=1e-9, tol_gap_rel=0, tol_feas=1e-9
proxqp     eps_abs=1e-9, eps_rel=0, eps_duality_gap_abs=1e-9, eps_duality_gap_rel=0
other      nothing
=========  ======================================================================

Status: ``Solution.found`` True → ``optimal``, downgraded to ``inaccurate`` when the loop's
own residual check fails. ``found`` False → the native status where qpsolvers exposes one in
``Solution.extras`` (piqp, proxqp, osqp, clarabel): infeasible / iteration_limit /
inaccurate ("solved inaccurate", "AlmostSolved") / error. Solvers that report nothing but
failure (quadprog, daqp, highs through qpsolvers) are diagnosed by an LP feasibility check
(scipy HiGHS, timed apart in ``info["diagnose_ns"]``, not in ``solve_ns``): ``infeasible``
when the LP says so, else ``error`` ("found no solution although the problem is feasible").
Known case: quadprog (Goldfarb–Idnani) raises "constraints are inconsistent" on degenerate
feasible problems — 6 task rows with the optimum on 2–3 bounds at once, ~10 % of the
6-row active-bound random problems — which therefore come out ``error``, never ``optimal``.
``info["native_status"]`` keeps the native word (or "found"/"not found").

This module also holds the small helpers shared by the native QP backends
(:func:`validate_problem`, :func:`judge`), so that every QP backend classifies its output
with the same check.
"""

from __future__ import annotations

import time
import warnings
from typing import Any, Mapping

import numpy as np
import qpsolvers

from ..errors import SettingError
from .base import Backend, StepSolution, Status, data_defect
from .check import residuals

# ---------------------------------------------------------------------------------------
# Helpers shared by the QP backends
# ---------------------------------------------------------------------------------------


def validate_problem(problem: qpsolvers.Problem) -> str | None:
    """Reason why ``problem`` cannot be handed to a solver, or None when it can.

    Rejected: missing P/A/b, mismatched shapes, non-finite P, q, A or b, NaN bounds.
    (±inf bounds are allowed; lb > ub is left to the solver, which reports infeasibility.)
    """
    P, q, A, b = problem.P, problem.q, problem.A, problem.b
    if P is None or q is None:
        return "problem has no P or q"
    n = q.shape[0]
    if np.shape(P) != (n, n):
        return f"P has shape {np.shape(P)}, expected ({n}, {n})"
    if A is None or b is None or A.ndim != 2 or A.shape[1] != n or b.shape != (A.shape[0],):
        return "A/b shapes do not match the number of variables"
    lb, ub = problem.lb, problem.ub
    if lb is None or ub is None:
        return "the step problem needs both lb and ub (±inf where unbounded)"
    if lb.shape != (n,) or ub.shape != (n,):
        return f"lb/ub have shapes {lb.shape}/{ub.shape}, expected ({n},)"
    if problem.G is not None:
        return "inequality rows G x ≤ h are not part of the step problem (3.10)"
    try:
        defect = data_defect(np.asarray(P, dtype=float), q, A, b, lb, ub)
    except Exception:  # e.g. a sparse P or an integer array of another layout
        defect = 0 if all(np.all(np.isfinite(np.asarray(v))) for v in (P, q, A, b)) else 1
    return (None, "P or q has non-finite entries", "A or b has non-finite entries",
            "lb or ub has NaN entries")[defect]


def error_solution(problem: qpsolvers.Problem, message: str, **info: Any) -> StepSolution:
    """StepSolution(status=error) with x = 0 (finite) and ``info["error"] = message``."""
    n = 0 if problem.q is None else int(problem.q.shape[0])
    info["error"] = message
    return StepSolution(x=np.zeros(n), status=Status.ERROR, info=info)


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


# ---------------------------------------------------------------------------------------
# qpsolvers:<solver>
# ---------------------------------------------------------------------------------------

#: Known keyword settings per qpsolvers solver (name → default shown; None = solver's own).
_KNOWN_SETTINGS: dict[str, dict[str, Any]] = {
    "daqp": {
        "primal_tol": 1e-6, "dual_tol": 1e-12, "zero_tol": 1e-11, "pivot_tol": 1e-8,
        "progress_tol": 1e-14, "cycle_tol": 10, "iter_limit": 10000, "eps_prox": -1e-6,
        "eta_prox": -1.0, "time_limit": 0.0,
    },
    "quadprog": {"factorized": False},
    "piqp": {
        "eps_abs": 1e-8, "eps_rel": 1e-9, "eps_duality_gap_abs": 1e-8,
        "eps_duality_gap_rel": 1e-9, "check_duality_gap": True, "max_iter": 250,
        "rho_init": 1e-6, "delta_init": 1e-4, "preconditioner_iter": 10,
        "iterative_refinement_always_enabled": False,
    },
    "highs": {
        "primal_feasibility_tolerance": 1e-7, "dual_feasibility_tolerance": 1e-7,
        "time_limit": float("inf"), "qp_iteration_limit": 2147483647,
    },
    "osqp": {
        "eps_abs": 1e-3, "eps_rel": 1e-3, "max_iter": 4000, "polishing": False,
        "polish_refine_iter": 3, "rho": 0.1, "sigma": 1e-6, "alpha": 1.6,
        "adaptive_rho": True, "scaling": 10, "check_termination": 25,
        "eps_prim_inf": 1e-4, "eps_dual_inf": 1e-4, "time_limit": 1e10,
    },
    "clarabel": {
        "tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8, "tol_ktratio": 1e-6,
        "max_iter": 200, "presolve_enable": True, "equilibrate_enable": True,
        "static_regularization_enable": True, "time_limit": float("inf"),
    },
    "proxqp": {
        "eps_abs": 1e-5, "eps_rel": 0.0, "eps_duality_gap_abs": 1e-4,
        "eps_duality_gap_rel": 0.0, "check_duality_gap": False, "max_iter": 100,
        "rho": 1e-6, "mu_eq": 1e-3, "mu_in": 1e-1, "compute_preconditioner": True,
        "backend": "dense",
    },
}

_HIGH_SETTINGS: dict[str, dict[str, Any]] = {
    "daqp": {"primal_tol": 1e-9},
    "quadprog": {},
    "piqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "eps_duality_gap_abs": 1e-9, "eps_duality_gap_rel": 0.0},
    "highs": {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "polishing": True, "max_iter": 20000},
    "clarabel": {"tol_gap_abs": 1e-9, "tol_gap_rel": 0.0, "tol_feas": 1e-9},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "eps_duality_gap_abs": 1e-9, "eps_duality_gap_rel": 0.0},
}

#: Per known solver, profile → keyword arguments passed to qpsolvers.
PROFILE_SETTINGS_BY_SOLVER: dict[str, dict[str, dict[str, Any]]] = {
    s: {"default": {}, "high": dict(_HIGH_SETTINGS[s])} for s in _KNOWN_SETTINGS
}
# ProxQP's own iteration cap lets one degenerate infeasible step run for a minute (see
# forceqp.solvers.proxqp); proxsuite's one-shot solve() takes no inner cap, so the outer one
# is lowered further, in both profiles (feasible step problems need <= 20 iterations).
_PROXQP_CAPS = {"max_iter": 100}
for _prof in PROFILE_SETTINGS_BY_SOLVER["proxqp"].values():
    _prof.update(_PROXQP_CAPS)


def _parse_loose(value: Any) -> Any:
    """For pass-through settings: turn a CLI string into bool/int/float when it looks like one."""
    if not isinstance(value, str):
        return value
    low = value.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(value)
        except ValueError:
            pass
    return value


class QPSolversBackend(Backend):
    """``qpsolvers:<solver>``: one ``qpsolvers.solve_problem`` call per step, no persistence.

    Args:
        solver_name: a name in ``qpsolvers.available_solvers``.
        profile: ``default`` (solver defaults) or ``high`` (see the module table).
        **settings: solver keyword arguments (validated for the known solvers).
    """

    name = "qpsolvers"
    SETTINGS: Mapping[str, Any] = {}
    PROFILE_SETTINGS: Mapping[str, Mapping[str, Any]] = {}

    def __init__(self, solver_name: str, profile: str = "default", **settings: Any) -> None:
        if solver_name not in qpsolvers.available_solvers:
            raise SettingError(
                f"qpsolvers has no installed solver '{solver_name}'; valid: "
                f"{', '.join(sorted(qpsolvers.available_solvers))}"
            )
        self.solver_name = solver_name
        self.name = f"qpsolvers:{solver_name}"  # type: ignore[misc]
        self.known = solver_name in _KNOWN_SETTINGS
        if self.known:
            self.SETTINGS = dict(_KNOWN_SETTINGS[solver_name])  # type: ignore[misc]
            self.PROFILE_SETTINGS = PROFILE_SETTINGS_BY_SOLVER[solver_name]  # type: ignore[misc]
        else:
            # Unknown solver: accept any keyword (default None = no coercion), parse strings.
            self.SETTINGS = {k: None for k in settings}  # type: ignore[misc]
            settings = {k: _parse_loose(v) for k, v in settings.items()}
        super().__init__(profile=profile, **settings)
        # Only what the profile or the user set is passed; the rest stays the solver's own.
        kwargs: dict[str, Any] = dict(self.PROFILE_SETTINGS.get(profile, {}))
        kwargs.update({k: self.settings[k] for k in self.user_settings})
        self.kwargs = kwargs

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """Solve one step problem through ``qpsolvers.solve_problem`` (built from scratch)."""
        bad = validate_problem(problem)
        if bad is not None:
            return error_solution(problem, bad)
        n = int(problem.q.shape[0])
        m = 0 if problem.A is None else int(problem.A.shape[0])
        info: dict[str, Any] = {"solver": self.solver_name}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter_ns()
                sol = qpsolvers.solve_problem(problem, solver=self.solver_name, **self.kwargs)
                t1 = time.perf_counter_ns()
        except Exception as exc:  # native solvers raise many types; never crash the loop
            return error_solution(problem, f"{type(exc).__name__}: {exc}", solver=self.solver_name)
        native = _native_status(self.solver_name, sol)
        info["native_status"] = native
        info["found"] = bool(sol.found)
        if sol.found:
            status = Status.OPTIMAL
        elif native == "not found":
            # The solver said nothing but "no solution" (quadprog, daqp, highs through
            # qpsolvers): tell infeasibility from a solver failure by an LP, off the clock.
            t2 = time.perf_counter_ns()
            try:
                feasible = lp_feasible(problem)
            except Exception:  # pragma: no cover - scipy failure
                feasible = None
            info["diagnose_ns"] = time.perf_counter_ns() - t2
            if feasible is False:
                status = Status.INFEASIBLE
            else:
                status = Status.ERROR
                info["error"] = (
                    f"{self.solver_name} found no solution"
                    + (" although the problem is feasible (LP check)" if feasible else "")
                )
        else:
            status = _status_not_found(native)
        # x is kept when the solver found one, or when it says its x is merely inaccurate or
        # iteration-limited; an infeasibility or error verdict gives zeros.
        usable = sol.found or status in (Status.INACCURATE, Status.ITERATION_LIMIT)
        x, status = judge(problem, sol.x if usable else None, status, self.check_tol, info)
        y = finite_or_none(sol.y, m) if sol.found else None
        z = finite_or_none(sol.z_box, n) if sol.found else None
        return StepSolution(
            x=x, status=status, iterations=_iterations(self.solver_name, sol), y=y, z_box=z,
            solve_ns=t1 - t0, setup_ns=0, info=info,
        )


def _native_status(solver: str, sol: qpsolvers.Solution) -> str:
    """Best available native status string from a qpsolvers Solution."""
    ex = sol.extras or {}
    info = ex.get("info")
    if info is not None:
        for attr in ("status", "status_val"):
            if hasattr(info, attr):
                return str(getattr(info, attr))
    if "status" in ex:
        return str(ex["status"])
    if "exitflag" in ex:
        return f"exitflag={ex['exitflag']}"
    return "found" if sol.found else "not found"


_INFEASIBLE_WORDS = ("infeasible", "infeas")
_ITER_WORDS = ("max_iter", "maxiter", "iteration", "iter_limit", "maxiterations")
_INACCURATE_WORDS = ("inaccurate", "almost")


def _status_not_found(native: str) -> Status:
    """Map a not-found native status string to a Status (best effort)."""
    low = native.lower()
    if any(w in low for w in _INFEASIBLE_WORDS):
        return Status.INFEASIBLE
    if any(w in low for w in _ITER_WORDS):
        return Status.ITERATION_LIMIT
    if any(w in low for w in _INACCURATE_WORDS):
        return Status.INACCURATE
    return Status.ERROR


def lp_feasible(problem: qpsolvers.Problem) -> bool:
    """LP feasibility of {A x = b, lb ≤ x ≤ ub} (scipy's HiGHS); used only after a failure."""
    from scipy.optimize import linprog

    n = int(problem.q.shape[0])
    lb = problem.lb if problem.lb is not None else np.full(n, -np.inf)
    ub = problem.ub if problem.ub is not None else np.full(n, np.inf)
    bounds = [(None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi)
              for lo, hi in zip(lb, ub)]
    res = linprog(np.zeros(n), A_eq=problem.A, b_eq=problem.b, bounds=bounds, method="highs")
    return res.status == 0


def _iterations(solver: str, sol: qpsolvers.Solution) -> int:
    ex = sol.extras or {}
    if "iterations" in ex:
        try:
            return int(np.sum(ex["iterations"]))
        except (TypeError, ValueError):
            return 0
    info = ex.get("info")
    for attr in ("iter", "iterations"):
        if info is not None and hasattr(info, attr):
            try:
                return int(getattr(info, attr))
            except (TypeError, ValueError):
                return 0
    return 0
