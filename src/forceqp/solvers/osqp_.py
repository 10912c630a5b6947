"""OSQP (ADMM) on its native API, persistent and warm-started: backend ``osqp``.

The step problem (3.10) ``min ½ xᵀPx + qᵀx  s.t.  A x = b,  lb ≤ x ≤ ub`` (the chapter's
P = 2I, q = 0, or any symmetric positive-definite P, dense, and q of another objective;
A = J(θ, â), b = ẋ̂_r; or the relaxed variant with x = [ω; δ]) is given to OSQP in its form
``l ≤ C x ≤ u`` with

    C = [A; I],   l = [b; lb],   u = [b; ub]      (±inf clipped to ±OSQP_INFTY = ±1e30).

C is stored as CSC with a *dense* pattern for the A block (every entry of A is a structural
nonzero, even when its value is 0) plus the identity, so its structure never changes and each
step is ``update(Ax=..., q=..., l=..., u=...)`` on the one ``osqp.OSQP`` object built on the
first solve. P is OSQP's upper triangle on a fixed pattern (:class:`.native.UpperTriangle`):
the diagonal when P is diagonal at setup (the chapter's P = 2I, relaxed diag(2I, 2ρI)), else
the full dense upper triangle, so a dense P that changes every step (the mass matrix) is one
``update(Px=...)`` of its n(n + 1)/2 values. P is re-sent only when it changed, and the object
is rebuilt only when the shape (n, m) changes or a diagonal pattern meets a non-diagonal P
(then the dense pattern is set up, once).

Warm start (``warm_start=True``): before each solve, ``warm_start(x, y)`` with the previous
step's primal x and dual y, when that step ended ``optimal`` or ``inaccurate`` with its own
residuals within 100·check_tol (a garbage iterate is never reused: then zeros). With
``warm_start=False`` OSQP's ``warm_starting`` is off and every solve starts from zero.

Duals: OSQP's y for ``l ≤ C x ≤ u`` satisfies ``P x + q + Cᵀ y = 0`` with y > 0 at an active
upper bound, which is forceqp's convention; so ``y = y_osqp[:m]`` and
``z_box = y_osqp[m:]``.

Status: SOLVED → optimal; SOLVED_INACCURATE → inaccurate; PRIMAL/DUAL_INFEASIBLE (and their
_INACCURATE forms) → infeasible; MAX_ITER_REACHED / TIME_LIMIT_REACHED → iteration_limit;
anything else → error. An ``infeasible`` is reported only when the reference's
least-squares stage confirms it (:func:`.output.confirm_infeasible`), else ``inaccurate``
with ``info["unconfirmed_infeasible"]`` (recorded: at eps 1e-9 OSQP has called a feasible
problem deep inside its box infeasible). Then the loop's own check (:func:`.output.judge`)
downgrades an ``optimal`` whose ‖A x − b‖∞ or box violation exceeds ``check_tol`` to
``inaccurate`` (``info["native_status"]`` keeps OSQP's word).

Input (the one ``solve()`` of :mod:`.native`): :func:`.check.check_step_problem` first; a rejected problem gets
:func:`.check.invalid_problem` (status ``error``), never a solver call.

Profiles (``default`` = OSQP 1.x's own defaults; ``high`` as qpbenchmark's high accuracy):

=========  ===========================================================
profile    sets
=========  ===========================================================
default    nothing: eps_abs = eps_rel = 1e-3, polish off, max_iter 4000
high       eps_abs = 1e-9, eps_rel = 0, polish = True, max_iter = 20000
=========  ===========================================================

``high`` raises max_iter beyond qpbenchmark's choice: at 1e-9 OSQP needs more than 4000
iterations on a share of the random step problems, and with 4000 its agreement with the
reference falls below the 99 % that tests/test_qp_backends.py requires.

Known traps (tested in tests/test_qp_backends.py, not hidden): at the default tolerance OSQP
reports ``solved`` 1e-4 and more away from the optimum on about half of the random step
problems, and with eps 1e-6 + polishing it has produced 1e9-sized "solutions" on sequences
with active bounds; the residual check catches the infeasible ones as ``inaccurate``.

Timing: ``solve_ns`` is the per-step data ``update`` (and warm start) plus the ``solve``
call — what a step costs the solver; the update alone is also in ``info["update_ns"]``. The
confirmation of an infeasible verdict is timed apart, in ``info["confirm_ns"]``.
``setup_ns`` is the object construction (``setup``) on the first step or a rebuild.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from .base import Status
from .native import NativeAnswer, NativeBackend, UpperTriangle
from .output import finite_or_none

_INF = 1e30


def _status_map() -> dict[int, Status]:
    import osqp

    S = osqp.SolverStatus
    return {
        int(S.OSQP_SOLVED): Status.OPTIMAL,
        int(S.OSQP_SOLVED_INACCURATE): Status.INACCURATE,
        int(S.OSQP_PRIMAL_INFEASIBLE): Status.INFEASIBLE,
        int(S.OSQP_PRIMAL_INFEASIBLE_INACCURATE): Status.INFEASIBLE,
        int(S.OSQP_DUAL_INFEASIBLE): Status.INFEASIBLE,
        int(S.OSQP_DUAL_INFEASIBLE_INACCURATE): Status.INFEASIBLE,
        int(S.OSQP_MAX_ITER_REACHED): Status.ITERATION_LIMIT,
        int(S.OSQP_TIME_LIMIT_REACHED): Status.ITERATION_LIMIT,
    }


class OSQPBackend(NativeBackend):
    """Persistent, warm-started OSQP on the step problem (3.10). See the module docstring."""

    name = "osqp"
    LABEL = "OSQP"
    SETTINGS = {
        "eps_abs": 1e-3,
        "eps_rel": 1e-3,
        "max_iter": 4000,
        "polish": False,
        "polish_refine_iter": 3,
        "rho": 0.1,
        "sigma": 1e-6,
        "alpha": 1.6,
        "adaptive_rho": True,
        "scaling": 10,
        "check_termination": 25,
        "eps_prim_inf": 1e-4,
        "eps_dual_inf": 1e-4,
        "time_limit": 1e10,
        "warm_start": True,
    }
    PROFILE_SETTINGS = {
        "default": {},
        "high": {"eps_abs": 1e-9, "eps_rel": 0.0, "polish": True, "max_iter": 20000},
    }

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile=profile, **settings)
        self._statuses = _status_map()
        self._solver: Any = None
        self._shape: tuple[int, int] | None = None
        self.reset()

    # -- state -------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the warm start (the native object is kept; it holds no run state we use)."""
        self._x_prev: np.ndarray | None = None
        self._y_prev: np.ndarray | None = None

    def _osqp_settings(self) -> dict[str, Any]:
        s = self.settings
        return {
            "eps_abs": s["eps_abs"], "eps_rel": s["eps_rel"], "max_iter": s["max_iter"],
            "polishing": s["polish"], "polish_refine_iter": s["polish_refine_iter"],
            "rho": s["rho"], "sigma": s["sigma"], "alpha": s["alpha"],
            "adaptive_rho": s["adaptive_rho"], "scaling": s["scaling"],
            "check_termination": s["check_termination"], "eps_prim_inf": s["eps_prim_inf"],
            "eps_dual_inf": s["eps_dual_inf"], "time_limit": s["time_limit"],
            "warm_starting": s["warm_start"], "verbose": False,
        }

    def _fill(self, problem: qpsolvers.Problem) -> None:
        """Write A, b, lb, ub into the preallocated C data and l/u buffers."""
        m = self._shape[1]
        if m:
            self._Cx[:, :m] = problem.A.T
            self._l[:m] = problem.b
            self._u[:m] = problem.b
        np.clip(problem.lb, -_INF, _INF, out=self._l[m:])
        np.clip(problem.ub, -_INF, _INF, out=self._u[m:])
        np.copyto(self._q, problem.q)

    def _setup(self, problem: qpsolvers.Problem, n: int, m: int) -> None:
        import osqp

        self._shape = (n, m)
        self._P = UpperTriangle(problem.P)
        P = self._P.csc()
        # C = [A; I] with a dense A block: column j holds rows 0..m-1 (A[:, j]) and m + j (1).
        self._Cx = np.ones((n, m + 1))
        self._l = np.full(n + m, -_INF)
        self._u = np.full(n + m, _INF)
        self._q = np.zeros(n)
        self._fill(problem)
        C_indices = np.empty((n, m + 1), dtype=np.int64)
        C_indices[:, :m] = np.arange(m)
        C_indices[:, m] = m + np.arange(n)
        C_indptr = np.arange(0, n * (m + 1) + 1, m + 1)
        C = sp.csc_matrix((self._Cx.ravel().copy(), C_indices.ravel(), C_indptr), shape=(m + n, n))
        solver = osqp.OSQP()
        solver.setup(P=P, q=self._q.copy(), A=C, l=self._l.copy(), u=self._u.copy(), **self._osqp_settings())
        self._solver = solver
        self.reset()

    # -- solve -------------------------------------------------------------------------

    def _drop(self) -> None:
        self._solver = None
        self.reset()

    def _call(self, problem: qpsolvers.Problem, n: int, m: int, info: dict[str, Any]) -> NativeAnswer:
        """Update the persistent object in place (or build it), warm-start, solve."""
        setup_ns = 0
        t0 = time.perf_counter_ns()
        rebuild = self._solver is None or self._shape != (n, m)
        P_changed = False
        if not rebuild:
            fit = self._P.refresh(problem.P)
            rebuild, P_changed = fit < 0, fit > 0
        if rebuild:
            self._setup(problem, n, m)
            setup_ns = time.perf_counter_ns() - t0
            info["rebuilt"] = True
        else:
            self._fill(problem)
            kw: dict[str, Any] = {}
            if P_changed:
                kw["Px"] = self._P.values
            self._solver.update(Ax=self._Cx.ravel(), q=self._q, l=self._l, u=self._u, **kw)
        if self.settings["warm_start"]:
            if self._x_prev is not None:
                self._solver.warm_start(x=self._x_prev, y=self._y_prev)
                info["warm_started"] = True
            elif not rebuild:
                self._solver.warm_start(x=np.zeros(n), y=np.zeros(n + m))
        t1 = time.perf_counter_ns()
        if not rebuild:
            info["update_ns"] = t1 - t0
        res = self._solver.solve(raise_error=False)
        t2 = time.perf_counter_ns()
        info["status_polish"] = int(getattr(res.info, "status_polish", 0))
        info["rho_estimate"] = float(getattr(res.info, "rho_estimate", np.nan))
        status = self._statuses.get(int(res.info.status_val), Status.ERROR)
        return NativeAnswer(status=status, native=str(res.info.status), x=res.x,
                            iterations=int(res.info.iter), solve_ns=t2 - t1, setup_ns=setup_ns,
                            raw=res.y)

    def _finish(self, ans: NativeAnswer, x: np.ndarray, status: Status, n: int, m: int,
                info: dict[str, Any]) -> tuple[np.ndarray | None, np.ndarray | None]:
        """y = y_osqp[:m], z_box = y_osqp[m:]; the warm start kept when the answer is sound."""
        usable = ans.status in (Status.OPTIMAL, Status.INACCURATE, Status.ITERATION_LIMIT)
        y_all = finite_or_none(ans.raw, n + m) if usable else None
        y = z = None
        if y_all is not None and status in (Status.OPTIMAL, Status.INACCURATE):
            y, z = y_all[:m], y_all[m:]
        self._remember(x, y_all, status, info)
        return y, z

    def _remember(self, x: np.ndarray, y_all: np.ndarray | None, status: Status, info: dict[str, Any]) -> None:
        """Keep (x, y) as next step's warm start only when this step's answer is sound."""
        ok = (
            status in (Status.OPTIMAL, Status.INACCURATE)
            and y_all is not None
            and max(info.get("eq_residual", np.inf), info.get("box_violation", np.inf)) <= 100.0 * self.check_tol
        )
        if ok:
            self._x_prev, self._y_prev = x.copy(), y_all
        else:
            self.reset()
