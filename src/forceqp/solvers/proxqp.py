"""ProxQP (proxsuite, dense) on its native API, persistent and warm-started: backend ``proxqp``.

The step problem (3.10) ``min ½ xᵀPx + qᵀx  s.t.  A x = b,  lb ≤ x ≤ ub`` (the chapter's
P = 2I, q = 0, or any symmetric positive-definite P, dense, and q of another objective;
A = J(θ, â), b = ẋ̂_r; or the relaxed variant with x = [ω; δ]) maps one to one onto a dense
ProxQP model with box constraints:

    proxsuite.proxqp.dense.QP(n, n_eq = m, n_in = 0, box_constraints=True)
    H = P, g = q, A = A, b = b, (no C rows), l_box = lb, u_box = ub.

±inf bounds (the relaxed problem's δ) are handed to proxsuite as they are: its box handling
treats infinite bounds as absent. The QP object is built and ``init``-ed on the first solve
(rebuilt only when (n, m) changes); every later step is ``update(H?, g, A, b, l_box, u_box)``
with H = P, dense, copied into the backend's own buffer and passed only when it changed (a
dense P that changes every step, the mass matrix, is passed every step).

Warm start (``warm_start=True``): ``initial_guess = WARM_START_WITH_PREVIOUS_RESULT``, set
once before ``init`` (the previous step's primal x, duals y and box duals, kept inside the
model; an explicit ``solve(x, y, z)`` cannot carry box duals in proxsuite 0.8 — it wants z of
size n_in = 0 — and switching ``initial_guess`` on a live model from the equality-constrained
guess to WARM_START_WITH_PREVIOUS_RESULT makes proxsuite 0.8 hang in ``solve``). A step that
did not end ``optimal``/``inaccurate`` with its own residuals within 100·check_tol is never
inherited: the model is then re-``init``-ed (cold, counted in ``setup_ns``) on the next step.
With ``warm_start=False`` every solve uses proxsuite's default
EQUALITY_CONSTRAINED_INITIAL_GUESS.

Retry (``retry_cold=True``): a warm-started solve that does not end PROXQP_SOLVED is redone
once from a cold re-``init`` in the same call. Warm-started from a far-away previous step
(e.g. unrelated random problems in sequence) ProxQP reports a false PRIMAL_INFEASIBLE on
several percent of feasible problems; the retry recovers them. It is recorded, not hidden:
``info["retried_cold"]``, ``info["warm_native_status"]`` (the first verdict), and both solves
and the re-init count in ``solve_ns``/``setup_ns``/``iterations``.

Duals: proxsuite's convention is ``H x + g + Aᵀ y + Cᵀ z_in + z_box = 0`` with z > 0 at an
active upper bound — forceqp's convention; the box part is ``results.z[n_in:]``.

Status: PROXQP_SOLVED → optimal; MAX_ITER_REACHED → iteration_limit; PRIMAL/DUAL_INFEASIBLE
→ infeasible, reported only when the reference's least-squares stage confirms it
(:func:`.output.confirm_infeasible`; else ``inaccurate`` with ``info["unconfirmed_infeasible"]``);
SOLVED_CLOSEST_PRIMAL_FEASIBLE → inaccurate; NOT_RUN/other → error; then the loop's own
residual check (:func:`.output.judge`) can downgrade ``optimal`` to ``inaccurate``.
Input (the one ``solve()`` of :mod:`.native`): :func:`.check.check_step_problem` first; a rejected problem (e.g. lb > ub by any gap,
which proxsuite's box handling would otherwise solve as if the box were not empty) gets
:func:`.check.invalid_problem` (status ``error``), never a solver call.
Known trap (recorded in the tests): ProxQP has reported PRIMAL_INFEASIBLE on feasible step
problems; unconfirmed, such a verdict comes out ``inaccurate``, and the loop falls back, as
for any non-optimal status.

Profiles (``default`` = proxsuite's own tolerances; ``high`` as qpbenchmark's high accuracy;
ProxQP has no polishing):

=========  ================================================================
profile    sets
=========  ================================================================
default    proxsuite's eps_abs = 1e-5, eps_rel = 0
high       eps_abs = 1e-9, eps_rel = 0 (duality gap not checked, as default)
=========  ================================================================

Iteration caps (both profiles): ``max_iter = 300`` outer and ``max_iter_in = 30`` inner
iterations instead of proxsuite's 10000 / 1500. On a degenerate infeasible step (lb = ub on a
joint with an unreachable b, or a singular J with b asking for motion along its null row)
proxsuite's infeasibility detection does not fire and its own caps let one solve run for
tens of seconds; with these caps it ends with ``iteration_limit`` within a few
milliseconds (the loop then falls back). On feasible step problems ProxQP needs far fewer
iterations, so the caps do not bind there (tests/test_qp_backends.py agreement test).

Timing: ``solve_ns`` is the per-step data ``update`` (and warm start) plus the ``solve``
call — what a step costs the solver; the update alone is also in ``info["update_ns"]``. The
confirmation of an infeasible verdict is timed apart, in ``info["confirm_ns"]``.
``setup_ns`` is the object construction plus ``init``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import qpsolvers

from .base import Status
from .native import NativeAnswer, NativeBackend, copy_if_changed
from .output import finite_or_none


class ProxQPBackend(NativeBackend):
    """Persistent, warm-started dense ProxQP on the step problem (3.10)."""

    name = "proxqp"
    LABEL = "ProxQP"
    SETTINGS = {
        "eps_abs": 1e-5,
        "eps_rel": 0.0,
        "max_iter": 300,
        "max_iter_in": 30,
        "check_duality_gap": False,
        "eps_duality_gap_abs": 1e-4,
        "eps_duality_gap_rel": 0.0,
        "eps_primal_inf": 1e-4,
        "eps_dual_inf": 1e-4,
        "default_rho": 1e-6,
        "default_mu_eq": 1e-3,
        "default_mu_in": 1e-1,
        "warm_start": True,
        "retry_cold": True,
    }
    PROFILE_SETTINGS = {
        "default": {},
        "high": {"eps_abs": 1e-9, "eps_rel": 0.0},
    }

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile=profile, **settings)
        from proxsuite import proxqp

        self._px = proxqp
        QSO = proxqp.QPSolverOutput
        self._statuses = {
            QSO.PROXQP_SOLVED: Status.OPTIMAL,
            QSO.PROXQP_MAX_ITER_REACHED: Status.ITERATION_LIMIT,
            QSO.PROXQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE,
            QSO.PROXQP_DUAL_INFEASIBLE: Status.INFEASIBLE,
            QSO.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: Status.INACCURATE,
        }
        self._qp: Any = None
        self._shape: tuple[int, int] | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the warm start (the model is re-``init``-ed on the next solve)."""
        self._prev_ok = False

    def _setup(self, problem: qpsolvers.Problem, n: int, m: int) -> None:
        qp = self._px.dense.QP(n, m, 0, True)
        st = qp.settings
        s = self.settings
        for key in ("eps_abs", "eps_rel", "max_iter", "max_iter_in", "check_duality_gap",
                    "eps_duality_gap_abs", "eps_duality_gap_rel", "eps_primal_inf",
                    "eps_dual_inf", "default_rho", "default_mu_eq", "default_mu_in"):
            setattr(st, key, s[key])
        st.verbose = False
        # Chosen once, before init: switching initial_guess between solves of one model
        # (EQUALITY_CONSTRAINED → WARM_START_WITH_PREVIOUS_RESULT) hangs proxsuite 0.8.
        IG = self._px.InitialGuess
        st.initial_guess = (
            IG.WARM_START_WITH_PREVIOUS_RESULT if s["warm_start"] else IG.EQUALITY_CONSTRAINED_INITIAL_GUESS
        )
        self._H = np.array(problem.P, dtype=float)
        copy_if_changed(problem.P, self._H)  # compile at setup
        A = problem.A if m else np.zeros((0, n))
        b = problem.b if m else np.zeros(0)
        qp.init(self._H, problem.q, A, b, None, None, None, problem.lb, problem.ub)
        self._qp = qp
        self._shape = (n, m)
        self._prev_ok = True  # nothing bad to inherit: the first solve starts cold

    def _drop(self) -> None:
        self._qp = None
        self.reset()

    def _call(self, problem: qpsolvers.Problem, n: int, m: int, info: dict[str, Any]) -> NativeAnswer:
        """Update the persistent dense model (or init it), solve; once more cold on a failed
        warm solve when ``retry_cold``."""
        setup_ns = solve_ns = 0
        iters = 0
        t0 = time.perf_counter_ns()
        rebuild = self._qp is None or self._shape != (n, m) or not self._prev_ok
        if rebuild:
            self._setup(problem, n, m)
            setup_ns += time.perf_counter_ns() - t0
            info["rebuilt"] = True
        else:
            H = self._H if copy_if_changed(problem.P, self._H) else None
            A = problem.A if m else None
            b = problem.b if m else None
            self._qp.update(H, problem.q, A, b, None, None, None, problem.lb, problem.ub)
            info["update_ns"] = time.perf_counter_ns() - t0
            info["warm_started"] = bool(self.settings["warm_start"])
        t1 = time.perf_counter_ns()
        self._qp.solve()
        solve_ns += time.perf_counter_ns() - t1
        native = self._qp.results.info.status
        iters += int(self._qp.results.info.iter)
        if (
            self.settings["retry_cold"] and info.get("warm_started")
            and self._statuses.get(native) is not Status.OPTIMAL
        ):
            # A warm start from a far-away previous step can end in a false
            # PRIMAL_INFEASIBLE: re-init cold and solve once more (recorded).
            info["warm_native_status"] = str(native)
            info["retried_cold"] = True
            t0 = time.perf_counter_ns()
            self._setup(problem, n, m)
            t1 = time.perf_counter_ns()
            setup_ns += t1 - t0
            self._qp.solve()
            solve_ns += time.perf_counter_ns() - t1
            native = self._qp.results.info.status
            iters += int(self._qp.results.info.iter)
        r = self._qp.results
        return NativeAnswer(status=self._statuses.get(native, Status.ERROR), native=str(native),
                            x=r.x, iterations=iters, solve_ns=solve_ns, setup_ns=setup_ns,
                            raw=(r.y, r.z))

    def _finish(self, ans: NativeAnswer, x: np.ndarray, status: Status, n: int, m: int,
                info: dict[str, Any]) -> tuple[np.ndarray | None, np.ndarray | None]:
        """y, and z_box = the box part of proxsuite's z; the next step warm only when sound."""
        y_raw, z_raw = ans.raw
        y = z = None
        if status in (Status.OPTIMAL, Status.INACCURATE):
            y = finite_or_none(y_raw, m)
            z_all = np.asarray(z_raw, dtype=float)
            z = finite_or_none(z_all[z_all.shape[0] - n:], n) if z_all.shape[0] >= n else None
        self._prev_ok = (
            y is not None and z is not None
            and max(info.get("eq_residual", np.inf), info.get("box_violation", np.inf)) <= 100.0 * self.check_tol
        )
        return y, z
