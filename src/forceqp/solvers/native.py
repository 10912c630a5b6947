"""The one ``solve()`` of the native QP-solver adapters (``osqp``, ``proxqp``, ``clarabel``,
``qpsolvers:<name>``): :class:`NativeBackend`.

Every adapter answers a step problem (3.10) in the same order, written once in
:meth:`NativeBackend.solve`:

1. the check (:func:`.check.check_step_problem`): a rejected problem gets
   :func:`.check.invalid_problem` (status ``error``) and no solver call;
2. the native call, the adapter's own :meth:`~NativeBackend._call` (conversion of the data
   into the solver's form, update of the persistent object, warm start, solve; it times
   itself into a :class:`NativeAnswer`); an exception from it (of the class's
   :attr:`~NativeBackend.CATCH` types, never KeyboardInterrupt/SystemExit) drops the adapter's
   native state (:meth:`~NativeBackend._drop`) and becomes status ``error`` with the
   exception's type and text;
3. the verdict: the native status mapped to :class:`.base.Status`
   (:meth:`~NativeBackend._classify`; by default an ``error`` names the native status and an
   ``infeasible`` stands only when the reference's least-squares stage confirms it,
   :func:`.output.infeasible_or_inaccurate`);
4. the loop's own residual check of x (:func:`.output.judge`);
5. the duals in forceqp's convention and what the adapter keeps for the next step
   (:meth:`~NativeBackend._finish`).

``solve_ns`` is the native call's :attr:`NativeAnswer.solve_ns` plus ``info["update_ns"]`` (the
data update, when the adapter records one): what a step costs the solver.

:class:`UpperTriangle` is the one conversion of P for the solvers that read its upper triangle
as CSC (OSQP, Clarabel): a fixed pattern chosen at setup and values refreshed in place.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import qpsolvers

import scipy.sparse as sp
from numba import njit

from .base import Backend, Status, StepSolution
from .check import check_step_problem, invalid_problem
from .output import infeasible_or_inaccurate, judge


@njit(cache=True)
def _refresh_upper(P, rows, cols, values, diagonal):  # pragma: no cover - compiled
    """−1 when ``diagonal`` and P has a nonzero off-diagonal entry (P leaves the pattern);
    else values[k] ← P[rows[k], cols[k]] and 1 when any value changed, 0 when none did."""
    n = P.shape[0]
    if diagonal:
        for i in range(n):
            for j in range(n):
                if i != j and P[i, j] != 0.0:
                    return -1
    changed = 0
    for k in range(rows.shape[0]):
        v = P[rows[k], cols[k]]
        if v != values[k]:
            values[k] = v
            changed = 1
    return changed


@njit(cache=True)
def copy_if_changed(src, dst) -> bool:  # pragma: no cover - compiled
    """dst ← src (2-D, same shape) when they differ anywhere; True when they did. No allocation."""
    changed = False
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            v = src[i, j]
            if v != dst[i, j]:
                dst[i, j] = v
                changed = True
    return changed


class UpperTriangle:
    """triu(P) as CSC on a fixed pattern, for solvers whose P is the upper triangle.

    The pattern is chosen once, from the P given at setup: the diagonal when P is diagonal (the
    chapter's P = 2I and its relaxed diag(2I, 2ρI)), else the full dense upper triangle
    {(i, j): i ≤ j} in column-major order (n(n + 1)/2 structural entries, explicit zeros kept),
    so a dense P that changes every step (e.g. the mass matrix M(θ)) never changes the
    structure. :meth:`refresh` writes the new values into :attr:`values` in place (no
    allocation) and says whether they changed — the vector the solver's update takes.
    """

    def __init__(self, P: np.ndarray) -> None:
        n = P.shape[0]
        self.n = n
        self.diagonal = bool(np.count_nonzero(P - np.diag(np.diag(P))) == 0)
        if self.diagonal:
            self.rows = self.cols = np.arange(n, dtype=np.int64)
        else:
            cols, rows = np.nonzero(np.triu(np.ones((n, n), dtype=bool)).T)  # column-major
            self.rows, self.cols = rows.astype(np.int64), cols.astype(np.int64)
        self.indptr = np.concatenate(([0], np.cumsum(np.bincount(self.cols, minlength=n)))).astype(np.int64)
        self.values = np.ascontiguousarray(P[self.rows, self.cols], dtype=float)
        _refresh_upper(P, self.rows, self.cols, self.values, self.diagonal)  # compile at setup

    def csc(self) -> sp.csc_matrix:
        """triu(P) on the pattern (its own copy of the values)."""
        return sp.csc_matrix((self.values.copy(), self.rows.copy(), self.indptr.copy()),
                             shape=(self.n, self.n))

    def refresh(self, P: np.ndarray) -> int:
        """1: values changed (re-send :attr:`values`); 0: unchanged; −1: P no longer fits the
        diagonal pattern (rebuild with a new :class:`UpperTriangle`)."""
        return int(_refresh_upper(P, self.rows, self.cols, self.values, self.diagonal))


@dataclass
class NativeAnswer:
    """What one native call produced, before forceqp's judgement.

    Attributes:
        status: the native status mapped to :class:`.base.Status` (before confirmation and
            the residual check).
        native: the native status word (``info["native_status"]``).
        x: the native primal x (any array-like, or None).
        iterations: native iterations.
        solve_ns: time of the solve call(s) (the data update is ``info["update_ns"]``).
        setup_ns: one-off construction time spent in this call.
        raw: the adapter's own (duals, native result object) for :meth:`NativeBackend._finish`.
    """

    status: Status
    native: str
    x: Any
    iterations: int
    solve_ns: int
    setup_ns: int = 0
    raw: Any = None


class NativeBackend(Backend):
    """A backend on a native QP solver: :meth:`solve` is the module's five steps; subclasses
    implement :meth:`_call`, :meth:`_finish` and, when they hold native state, :meth:`_drop`.
    """

    #: the solver's name in error messages ("OSQP status …")
    LABEL: ClassVar[str] = ""
    #: exception types from the native call turned into status ``error``
    CATCH: ClassVar[type[BaseException] | tuple[type[BaseException], ...]] = Exception

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """One step problem through the native solver (module docstring)."""
        bad = check_step_problem(problem)
        if bad is not None:
            return invalid_problem(problem, bad)
        n = int(problem.q.shape[0])
        m = int(problem.A.shape[0])
        info: dict[str, Any] = self._new_info()
        try:
            ans = self._call(problem, n, m, info)
        except self.CATCH as exc:  # never let a native failure escape into the loop
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            self._drop()
            return invalid_problem(problem, f"{type(exc).__name__}: {exc}", **self._new_info())
        status, usable = self._classify(problem, ans, info)
        x, status = judge(problem, ans.x if usable else None, status, self.check_tol, info)
        y, z = self._finish(ans, x, status, n, m, info)
        return StepSolution(
            x=x, status=status, iterations=ans.iterations, y=y, z_box=z,
            solve_ns=ans.solve_ns + info.get("update_ns", 0), setup_ns=ans.setup_ns, info=info,
        )

    def _new_info(self) -> dict[str, Any]:
        """The info dict a step starts with (also the extra info of a native exception)."""
        return {}

    def _call(self, problem: qpsolvers.Problem, n: int, m: int, info: dict[str, Any]) -> NativeAnswer:
        """Convert, update, warm-start and solve; time it (module docstring, step 2)."""
        raise NotImplementedError  # pragma: no cover

    def _classify(self, problem: qpsolvers.Problem, ans: NativeAnswer,
                  info: dict[str, Any]) -> tuple[Status, bool]:
        """(status, whether x is usable): x kept for optimal / inaccurate / iteration_limit;
        ``error`` names the native status; ``infeasible`` confirmed or ``inaccurate``."""
        info["native_status"] = ans.native
        status = ans.status
        usable = status in (Status.OPTIMAL, Status.INACCURATE, Status.ITERATION_LIMIT)
        if status is Status.ERROR:
            info["error"] = f"{self.LABEL} status {ans.native}"
        elif status is Status.INFEASIBLE:  # no x either way; confirmed or inaccurate
            status = infeasible_or_inaccurate(problem, info, self.name)
        return status, usable

    def _finish(self, ans: NativeAnswer, x: np.ndarray, status: Status, n: int, m: int,
                info: dict[str, Any]) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The duals (y, z_box) in forceqp's convention; keep what the next step needs."""
        raise NotImplementedError  # pragma: no cover

    def _drop(self) -> None:
        """Forget the native object after a native exception (rebuilt on the next step)."""
