"""Any qpsolvers solver as a backend: ``qpsolvers:<solver>`` (the path mink users know).

Each step calls ``qpsolvers.solve_problem(problem, solver=<solver>, **kwargs)`` on the step
problem (3.10) (or its relaxed variant), i.e. ``min ½ xᵀPx + qᵀx  s.t.  A x = b,
lb ≤ x ≤ ub`` with P = 2I, q = 0 (the chapter's) or any symmetric positive-definite P, dense,
and q (P and q passed as they are), A = J(θ, â), b = ẋ̂_r. There is **no persistence** on this path:
qpsolvers converts the problem and builds a fresh native solver object on every call, and
nothing is warm-started (most of its solvers ignore ``initvals``). That per-call overhead is
the point of comparison with the native backends (:mod:`.osqp_`, :mod:`.proxqp`,
:mod:`.clarabel_`; the per-call times are in benchmarks/README.md).

Settings are forwarded to the solver as keyword arguments. qpsolvers passes ``**kwargs`` on
to the native solver unchecked (a misspelt name is silently ignored by some solvers, an
exception at the first solve by others), so forceqp holds the valid keyword names of every
installed qpsolvers solver (:data:`SOLVER_SETTINGS`: the native solver's documented options,
its default shown); anything else raises :class:`~forceqp.errors.SettingError` when the
backend is built. A solver qpsolvers reports installed but forceqp has no option list for
accepts no settings (SettingError names it); its profiles pass nothing.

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
scs        eps_abs=1e-9, eps_rel=0
other      nothing
=========  ======================================================================

Input (the one ``solve()`` of :mod:`.native`): :func:`.check.check_step_problem` first; a rejected problem gets
:func:`.check.invalid_problem` (status ``error``) and no solver call (daqp, clarabel and piqp
"solve" a box with lb > ub by a tolerance-sized gap).

Status: ``Solution.found`` True → ``optimal``, downgraded to ``inaccurate`` when the loop's
own residual check (:func:`.output.judge`) fails. ``found`` False → the native status where
qpsolvers exposes one in ``Solution.extras`` (piqp, proxqp, osqp, clarabel): infeasible /
iteration_limit / inaccurate ("solved inaccurate", "AlmostSolved") / error. Every
infeasibility verdict is confirmed by the reference's least-squares stage
(:func:`.output.confirm_infeasible`, timed apart in ``info["confirm_ns"]``, not in
``solve_ns``): an unconfirmed native "infeasible" becomes ``inaccurate``. Solvers that report
nothing but failure (quadprog, daqp, highs through qpsolvers) are diagnosed the same way:
``infeasible`` when confirmed, else ``error`` ("found no solution although the problem is
feasible").
Known case: quadprog (Goldfarb–Idnani) raises "constraints are inconsistent" on degenerate
feasible problems — 6 task rows with the optimum on 2–3 bounds at once — which therefore
come out ``error``, never ``optimal`` (its agreement rate in tests/test_qp_backends.py).
``info["native_status"]`` keeps the native word (or "found"/"not found").
"""

from __future__ import annotations

import time
import warnings
from typing import Any, Mapping

import numpy as np
import qpsolvers

from ..errors import SettingError
from .base import Status
from .native import NativeAnswer, NativeBackend
from .output import confirm_infeasible, finite_or_none

# ---------------------------------------------------------------------------------------
# qpsolvers:<solver>
# ---------------------------------------------------------------------------------------

#: Valid keyword settings per qpsolvers solver (name → the native default, whose type the
#: value is coerced to). Only what the profile or the user sets is passed on.
SOLVER_SETTINGS: dict[str, dict[str, Any]] = {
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
    # SCS 3.x documented settings (scs.readthedocs.io, "Settings"); time_limit_secs 0 = none.
    "scs": {
        "normalize": True, "scale": 0.1, "adaptive_scale": True, "rho_x": 1e-6,
        "max_iters": 100000, "eps_abs": 1e-4, "eps_rel": 1e-4, "eps_infeas": 1e-7,
        "alpha": 1.5, "time_limit_secs": 0.0, "acceleration_lookback": 10,
        "acceleration_interval": 10,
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
    "scs": {"eps_abs": 1e-9, "eps_rel": 0.0},
}

#: Per solver with settings, profile → keyword arguments passed to qpsolvers.
PROFILE_SETTINGS_BY_SOLVER: dict[str, dict[str, dict[str, Any]]] = {
    s: {"default": {}, "high": dict(_HIGH_SETTINGS[s])} for s in SOLVER_SETTINGS
}
# ProxQP's own iteration cap lets one degenerate infeasible step run for a minute (see
# forceqp.solvers.proxqp); proxsuite's one-shot solve() takes no inner cap, so the outer one
# is lowered further, in both profiles (feasible step problems need <= 20 iterations).
_PROXQP_CAPS = {"max_iter": 100}
for _prof in PROFILE_SETTINGS_BY_SOLVER["proxqp"].values():
    _prof.update(_PROXQP_CAPS)


class QPSolversBackend(NativeBackend):
    """``qpsolvers:<solver>``: one ``qpsolvers.solve_problem`` call per step, no persistence.

    Args:
        solver_name: a name in ``qpsolvers.available_solvers``.
        profile: ``default`` (solver defaults) or ``high`` (see the module table).
        **settings: solver keyword arguments (names checked against :data:`SOLVER_SETTINGS`).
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
        if solver_name in SOLVER_SETTINGS:
            self.SETTINGS = dict(SOLVER_SETTINGS[solver_name])  # type: ignore[misc]
            self.PROFILE_SETTINGS = PROFILE_SETTINGS_BY_SOLVER[solver_name]  # type: ignore[misc]
        elif settings:
            raise SettingError(
                f"setting(s) {', '.join(sorted(settings))} for solver '{self.name}': forceqp has no "
                f"option list for this qpsolvers solver, so it accepts no settings (solvers with "
                f"settings: {', '.join(sorted(SOLVER_SETTINGS))})"
            )
        super().__init__(profile=profile, **settings)
        # Only what the profile or the user set is passed; the rest stays the solver's own.
        kwargs: dict[str, Any] = dict(self.PROFILE_SETTINGS.get(profile, {}))
        kwargs.update({k: self.settings[k] for k in self.user_settings})
        self.kwargs = kwargs

    def _new_info(self) -> dict[str, Any]:
        return {"solver": self.solver_name}

    def _call(self, problem: qpsolvers.Problem, n: int, m: int, info: dict[str, Any]) -> NativeAnswer:
        """One ``qpsolvers.solve_problem`` call (qpsolvers converts and builds from scratch)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter_ns()
            sol = qpsolvers.solve_problem(problem, solver=self.solver_name, **self.kwargs)
            t1 = time.perf_counter_ns()
        native = _native_status(self.solver_name, sol)
        status = Status.OPTIMAL if sol.found else _status_not_found(native)
        return NativeAnswer(status=status, native=native, x=sol.x,
                            iterations=_iterations(self.solver_name, sol), solve_ns=t1 - t0, raw=sol)

    def _classify(self, problem: qpsolvers.Problem, ans: NativeAnswer,
                  info: dict[str, Any]) -> tuple[Status, bool]:
        """found → optimal; a bare "not found" → infeasible when confirmed, else error; a
        native word → its status (x kept for inaccurate / iteration_limit)."""
        sol = ans.raw
        info["native_status"] = ans.native
        info["found"] = bool(sol.found)
        # x is kept when the solver found one, or when it says its x is merely inaccurate or
        # iteration-limited; an infeasibility or error verdict gives zeros.
        usable = bool(sol.found)
        if sol.found:
            status = Status.OPTIMAL
        elif ans.native == "not found":
            # The solver said nothing but "no solution" (quadprog, daqp, highs through
            # qpsolvers): tell infeasibility from a solver failure, off the clock.
            if confirm_infeasible(problem, info, self.name):
                status = Status.INFEASIBLE
            else:
                status = Status.ERROR
                info["error"] = f"{self.solver_name} found no solution although the problem is feasible"
        else:
            status = ans.status
            usable = status in (Status.INACCURATE, Status.ITERATION_LIMIT)
            if status is Status.INFEASIBLE and not confirm_infeasible(problem, info, self.name):
                status = Status.INACCURATE  # unconfirmed: no x either way
        return status, usable

    def _finish(self, ans: NativeAnswer, x: np.ndarray, status: Status, n: int, m: int,
                info: dict[str, Any]) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The solver's y and z_box when it found a solution (finite, right sizes)."""
        sol = ans.raw
        y = finite_or_none(sol.y, m) if sol.found else None
        z = finite_or_none(sol.z_box, n) if sol.found else None
        return y, z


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
