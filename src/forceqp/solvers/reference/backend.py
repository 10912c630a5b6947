"""The ``reference`` backend: the exact, certified solver of the step QP (3.10).

    min ½ xᵀ P x + qᵀ x   s.t.   A x = b,   lb ≤ x ≤ ub                        (3.10)

with P symmetric positive definite, A of m rows (possibly rank deficient) and a box that may be
infinite per entry. Dispatch (:func:`.dense.solve_any`): for a diagonal P = diag(d), d > 0, per
step (:mod:`.step`) the dual semismooth Newton method on λ (:mod:`.dual_newton`), warm-started
from the previous step's λ, certified by the KKT certificate (:mod:`.certificate`); when the
equality misses the box, the least-squares compromise (:mod:`.least_squares`). For a dense P
the dual active-set method of :mod:`.dense`, warm-started from the previous step's active set,
with the certificate and the compromise for the general objective. Every call is checked by :mod:`forceqp.solvers.check` (the
structure here, the values inside the compiled step).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import qpsolvers

from ..base import Backend, StepSolution, Status
from ..check import VALUE_MESSAGES, invalid_problem, structure_defect
from .dense import DENSE_BASE, NOT_PD, NOT_PD_MESSAGE, solve_any, with_dense_slabs
from .workspace import (DEFECT, FALLBACK, INFEASIBLE, INVALID, ITERATIONS, KKT, NOT_CONVERGED,
                        RECORD, SOLVED, STAGE1_RESIDUAL, Workspace, X, Y, Z, forget,
                        make_workspace)

_clock = time.perf_counter_ns

#: kernel code → Status (the one status vocabulary at the Python boundary)
STATUS = {SOLVED: Status.OPTIMAL, INFEASIBLE: Status.INFEASIBLE, NOT_CONVERGED: Status.INACCURATE}


class ReferenceBackend(Backend):
    """Exact solver of (3.10): dual semismooth Newton with exact line search for a diagonal P,
    the dual active-set method for a dense P; warm-started.

    Per step: ``optimal`` only when the KKT certificate of this step's problem holds
    (:func:`.certificate.certified`: dual residuals within ``cert_tol`` + their rounding
    floor, ‖A x − b‖∞ within ``cert_tol`` + its rounding floor and the profile's check
    tolerance); otherwise the least-squares compromise, ``infeasible`` when its stage-1
    residual exceeds ``feas_tol``, else ``inaccurate``.

    Settings:
        tol: relative stopping tolerance of the Newton iteration on ‖A x − b‖∞.
        cert_tol: absolute KKT tolerance under which a solution is called optimal.
        feas_tol: stage-1 residual ‖A x₁ − b‖∞ above which the step is infeasible.
        max_iter: Newton iteration limit (per stage).
        warm_start: start from the previous step's λ.

    ``info`` carries ``fallback`` (True when the least-squares stage ran), ``kkt`` (the
    certificate's max) and, after the least-squares stage, ``stage1_residual``.
    """

    name = "reference"
    is_qp_solver = True
    SETTINGS = {"tol": 1e-13, "cert_tol": 1e-10, "feas_tol": 1e-9, "max_iter": 50, "warm_start": True}

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        self._ws: Workspace | None = None
        self._shape: tuple[int, int] | None = None
        #: per workspace: (work, its record row, the answer rows x, y, z cut to n, m, n)
        self._views: tuple[np.ndarray, ...] = ()

    def reset(self) -> None:
        """Forget the warm start (λ, the stage-1 working set, the infeasible flag)."""
        if self._ws is not None:
            forget(self._ws)
            self._ws.work[DENSE_BASE:] = 0.0

    def _workspace(self, m: int, n: int) -> None:
        s = self.settings
        ws = make_workspace(m, n, max_iter=int(s["max_iter"]), tol=float(s["tol"]),
                            cert_tol=float(s["cert_tol"]), feas_tol=float(s["feas_tol"]),
                            check_tol=float(self.check_tol), warm_start=bool(s["warm_start"]))
        ws = with_dense_slabs(ws, m, n)
        vec = ws.vec
        self._ws = ws
        self._views = (ws.work, vec[RECORD], vec[X, :n], vec[Y, :m], vec[Z, :n])
        self._shape = (m, n)

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """Solve (3.10) exactly, or return the least-squares compromise (class docstring)."""
        msg = structure_defect(problem)
        if msg is not None:
            return invalid_problem(problem, msg)
        A = problem.A
        setup = 0
        if A.shape != self._shape:
            t0 = _clock()
            self._workspace(*A.shape)
            setup = _clock() - t0
        work, record, x, y, z = self._views
        t1 = _clock()
        code = solve_any(problem.P, problem.q, A, problem.b, problem.lb, problem.ub, work)
        ns = _clock() - t1
        rec = record.tolist()
        if code == INVALID:
            defect = int(rec[DEFECT])
            return invalid_problem(problem, NOT_PD_MESSAGE if defect == NOT_PD
                                   else VALUE_MESSAGES[defect])
        if rec[FALLBACK]:
            info = {"fallback": True, "kkt": rec[KKT], "stage1_residual": rec[STAGE1_RESIDUAL]}
        else:
            info = {"fallback": False, "kkt": rec[KKT]}
        # copies: the answer is the caller's, the next step overwrites the workspace
        return StepSolution(x.copy(), STATUS[code], int(rec[ITERATIONS]), y.copy(), z.copy(), ns,
                            setup, info)
