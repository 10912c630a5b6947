"""Clarabel (interior point) on its native API, persistent with data updates: ``clarabel``.

The step problem (3.10) ``min ½ xᵀPx + qᵀx  s.t.  A x = b,  lb ≤ x ≤ ub`` (the chapter's
P = 2I, q = 0, or any symmetric positive-definite P, dense, and q of another objective;
A = J(θ, â), b = ẋ̂_r; or the relaxed variant with x = [ω; δ]) in Clarabel's conic form
``min ½ xᵀPx + qᵀx  s.t.  C x + s = d,  s ∈ K``:

    C = [ A ; I_U ; −I_L ],   d = [ b ; ub_U ; −lb_L ],   K = {0}^m × R₊^|U| × R₊^|L|,

where U (L) are the variables with a finite upper (lower) bound: an infinite bound (the relaxed
problem's δ) gets no row at all, rather than a huge number that an interior-point method
would have to carry as a slack. The A block is stored with a dense pattern so the structure
never changes while A's values do.

Data updating (looked up for clarabel 0.11: ``DefaultSolver.update(P=, q=, A=, b=)`` takes
full nonzero-value vectors of the *same* sparsity pattern, allowed only with
``presolve_enable=False`` and ``input_sparse_dropzeros=False`` — checked with
``is_data_update_allowed()``): one ``DefaultSolver`` is built on the first solve and each step
is ``update(q=, A=, b=)`` (and ``P=`` only when P changed). P is its upper triangle on a
fixed pattern (:class:`.native.UpperTriangle`: the diagonal for a diagonal P, else the full
dense upper triangle, so a dense P that changes every step is one ``update(P=...)`` of its
n(n + 1)/2 values). The solver is rebuilt only when the shape (n, m), the set of finite
bounds (U, L) changes, or a diagonal pattern meets a non-diagonal P.

Warm start: none. Clarabel 0.11 has no warm start of its iterates (an interior-point method
restarts from its own initial point; the update saves the setup — equilibration structure,
KKT symbolic factorization, allocations — not iterations). ``warm_start`` is accepted for a
uniform command line and has no effect here.

Duals: Clarabel's z ∈ K* satisfies ``P x + q + Cᵀ z = 0``, so y = z[:m] and
z_box = z_U − z_L scattered to the variables (z_U, z_L ≥ 0): positive at an active upper
bound, negative at a lower one — forceqp's convention.

Status: Solved → optimal; AlmostSolved → inaccurate; (Almost)PrimalInfeasible,
(Almost)DualInfeasible → infeasible, reported only when the reference's least-squares stage
confirms it (:func:`.output.confirm_infeasible`; else ``inaccurate`` with
``info["unconfirmed_infeasible"]``); MaxIterations, MaxTime → iteration_limit; NumericalError,
InsufficientProgress and the rest → error; then the loop's own residual check
(:func:`.output.judge`) can downgrade ``optimal`` to ``inaccurate``.
Input (the one ``solve()`` of :mod:`.native`): :func:`.check.check_step_problem` first; a rejected problem (e.g. lb > ub by any gap,
which an interior-point method may "solve" to within its tolerance) gets
:func:`.check.invalid_problem` (status ``error``), never a solver call.

Profiles (``default`` = Clarabel's own defaults; ``high`` as qpbenchmark's high accuracy;
Clarabel has no polishing):

=========  ===================================================================
profile    sets
=========  ===================================================================
default    nothing: tol_gap_abs = tol_gap_rel = tol_feas = 1e-8, max_iter = 200
high       tol_gap_abs = 1e-9, tol_gap_rel = 0, tol_feas = 1e-9
=========  ===================================================================

Timing: ``solve_ns`` is the per-step data ``update`` (and warm start) plus the ``solve``
call — what a step costs the solver; the update alone is also in ``info["update_ns"]``. The
confirmation of an infeasible verdict is timed apart, in ``info["confirm_ns"]``.
``setup_ns`` is the ``DefaultSolver`` construction.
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


class ClarabelBackend(NativeBackend):
    """Persistent Clarabel ``DefaultSolver`` with per-step data updates."""

    name = "clarabel"
    LABEL = "Clarabel"
    CATCH = BaseException  # Rust panics surface as PanicException (a BaseException)
    SETTINGS = {
        "tol_gap_abs": 1e-8,
        "tol_gap_rel": 1e-8,
        "tol_feas": 1e-8,
        "tol_ktratio": 1e-6,
        "max_iter": 200,
        "equilibrate_enable": True,
        "static_regularization_enable": True,
        "iterative_refinement_enable": True,
        "warm_start": True,
    }
    PROFILE_SETTINGS = {
        "default": {},
        "high": {"tol_gap_abs": 1e-9, "tol_gap_rel": 0.0, "tol_feas": 1e-9},
    }

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile=profile, **settings)
        import clarabel

        self._cl = clarabel
        S = clarabel.SolverStatus
        self._statuses = {
            str(S.Solved): Status.OPTIMAL,
            str(S.AlmostSolved): Status.INACCURATE,
            str(S.PrimalInfeasible): Status.INFEASIBLE,
            str(S.DualInfeasible): Status.INFEASIBLE,
            str(S.AlmostPrimalInfeasible): Status.INFEASIBLE,
            str(S.AlmostDualInfeasible): Status.INFEASIBLE,
            str(S.MaxIterations): Status.ITERATION_LIMIT,
            str(S.MaxTime): Status.ITERATION_LIMIT,
        }
        self._solver: Any = None
        self._key: tuple | None = None

    def reset(self) -> None:
        """Nothing to forget: Clarabel keeps no iterate between solves."""

    def _native_settings(self) -> Any:
        st = self._cl.DefaultSettings()
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio", "max_iter",
                    "equilibrate_enable", "static_regularization_enable",
                    "iterative_refinement_enable"):
            setattr(st, key, self.settings[key])
        st.verbose = False
        st.presolve_enable = False  # data updates need it off
        st.input_sparse_dropzeros = False  # keep the dense A pattern
        st.chordal_decomposition_enable = False
        return st

    def _fill(self, problem: qpsolvers.Problem) -> None:
        """Write A, b and the finite bounds into the preallocated C data and d."""
        m = self._m
        if m:
            self._Cx[:, :m] = problem.A.T
            self._d[:m] = problem.b
        kU = self._U.size
        if kU:
            self._d[m:m + kU] = problem.ub[self._U]
        if self._L.size:
            self._d[m + kU:] = -problem.lb[self._L]

    def _setup(self, problem: qpsolvers.Problem, n: int, m: int, key: tuple) -> None:
        self._key, self._m = key, m
        lb, ub = problem.lb, problem.ub
        hasU, hasL = np.isfinite(ub), np.isfinite(lb)
        self._U, self._L = np.flatnonzero(hasU), np.flatnonzero(hasL)
        kU, kL = self._U.size, self._L.size
        # Column j of C: rows 0..m-1 (A[:, j]), then m + rank_U(j) (+1), then m + kU + rank_L(j) (−1).
        per_col = m + hasU.astype(int) + hasL.astype(int)
        indptr = np.concatenate(([0], np.cumsum(per_col)))
        width = m + 2
        self._Cx = np.zeros((n, width))
        idx = np.zeros((n, width), dtype=np.int64)
        valid = np.zeros((n, width), dtype=bool)
        idx[:, :m] = np.arange(m)
        valid[:, :m] = True
        rankU = np.cumsum(hasU) - 1
        rankL = np.cumsum(hasL) - 1
        for j in range(n):
            k = m
            if hasU[j]:
                idx[j, k], self._Cx[j, k], valid[j, k] = m + rankU[j], 1.0, True
                k += 1
            if hasL[j]:
                idx[j, k], self._Cx[j, k], valid[j, k] = m + kU + rankL[j], -1.0, True
        self._valid = valid
        self._d = np.zeros(m + kU + kL)
        self._fill(problem)
        C = sp.csc_matrix((self._Cx[valid], idx[valid], indptr), shape=(m + kU + kL, n))
        self._P = UpperTriangle(problem.P)
        P = self._P.csc()
        cones = []
        if m:
            cones.append(self._cl.ZeroConeT(m))
        if kU + kL:
            cones.append(self._cl.NonnegativeConeT(kU + kL))
        solver = self._cl.DefaultSolver(P, np.array(problem.q, dtype=float), C, self._d.copy(), cones,
                                        self._native_settings())
        self._updatable = bool(solver.is_data_update_allowed())
        self._solver = solver

    def _structure_key(self, problem: qpsolvers.Problem, n: int, m: int) -> tuple:
        return (n, m, np.isfinite(problem.lb).tobytes(), np.isfinite(problem.ub).tobytes())

    def _drop(self) -> None:
        self._solver = None

    def _call(self, problem: qpsolvers.Problem, n: int, m: int, info: dict[str, Any]) -> NativeAnswer:
        """Update the persistent solver's data (or build it), solve."""
        setup_ns = 0
        t0 = time.perf_counter_ns()
        key = self._structure_key(problem, n, m)
        rebuild = self._solver is None or key != self._key or not self._updatable
        P_changed = False
        if not rebuild:
            fit = self._P.refresh(problem.P)
            rebuild, P_changed = fit < 0, fit > 0
        if rebuild:
            self._setup(problem, n, m, key)
            setup_ns = time.perf_counter_ns() - t0
            info["rebuilt"] = True
        else:
            self._fill(problem)
            kw: dict[str, Any] = {}
            if P_changed:
                kw["P"] = self._P.values
            self._solver.update(q=np.array(problem.q, dtype=float), A=self._Cx[self._valid], b=self._d, **kw)
            info["update_ns"] = time.perf_counter_ns() - t0
        t1 = time.perf_counter_ns()
        sol = self._solver.solve()
        t2 = time.perf_counter_ns()
        native = str(sol.status)
        return NativeAnswer(status=self._statuses.get(native, Status.ERROR), native=native,
                            x=np.asarray(sol.x), iterations=int(sol.iterations), solve_ns=t2 - t1,
                            setup_ns=setup_ns, raw=sol.z)

    def _finish(self, ans: NativeAnswer, x: np.ndarray, status: Status, n: int, m: int,
                info: dict[str, Any]) -> tuple[np.ndarray | None, np.ndarray | None]:
        """y = z[:m]; z_box = z_U − z_L scattered to the variables."""
        y = z_box = None
        if status in (Status.OPTIMAL, Status.INACCURATE):
            kU = self._U.size
            zz = finite_or_none(ans.raw, m + kU + self._L.size)
            if zz is not None:
                y = zz[:m].copy()
                z_box = np.zeros(n)
                z_box[self._U] += zz[m:m + kU]
                z_box[self._L] -= zz[m + kU:]
        return y, z_box
