"""The RNN backends: the chapter's network beside the robot (``rnn``) and run to its fixed
point each step (``rnn-converged``).

Both validate each problem with :func:`forceqp.solvers.check.check_step_problem` (the
structural part here, the value part compiled into their kernels) and answer a rejected one
with :func:`~forceqp.solvers.check.invalid_problem` (status ``error``, x = 0, state untouched).
They keep (x, λ) between steps (λ in the chapter's scaling; the returned duals are y = 2λ and
z_box = −(P x + q + Aᵀy), :mod:`~forceqp.solvers.rnn.network`). A diagonal P runs the
chapter's network (*), any other (symmetric positive definite, dense) P the projection network
(**) of :mod:`~forceqp.solvers.rnn.network`, whose equilibrium is the same KKT point. The
state, the settings and the outputs live in one workspace array
(:mod:`~forceqp.solvers.rnn.workspace`), the kernel's one argument besides the problem.

What the network needs from the loop — the control period dt and its time constant ε — are
settings, given once to the constructor (the loop passes its own when the class declares
them); :meth:`RNNBackend.reset` returns the state to 0 (or to a given ω₀) at a run's start.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import qpsolvers

from ...errors import SettingError
from ..base import Backend, StepSolution, Status
from ..check import VALUE_MESSAGES, invalid_problem, structure_defect
from .converged import converge
from .integrators import INTEGRATORS, run_period
from .network import (
    BOX_VIOLATION,
    EQ_RESIDUAL,
    INFEASIBLE,
    ITERATION_LIMIT,
    LAMBDA_INF,
    OK,
    PRECONDITIONER_FAILED,
    STATE_NOT_FINITE,
    STATIONARITY,
)
from .workspace import (
    CHECK_EVERY,
    CLAMP,
    DENSE,
    DTAU,
    H_OVER_EPS as _H_OVER_EPS_FIELD,
    ITERATIONS,
    LEAK,
    MAX_SUB,
    METHOD,
    NSUB,
    PRECOND,
    PROJECT_STATE,
    TOL,
    Workspace,
    make_workspace,
)

#: Default sub-step as a fraction of ε: h = ε/80, i.e. ⌈80·dt/ε⌉ sub-steps per period (why:
#: README, "Decisions", RNN; tests/test_closed_loop_backends.py checks the closed loop's
#: convergence in h).
H_OVER_EPS = 1.0 / 80.0

#: Messages of the kernel outcomes that are errors (the problem's value defects first).
_ERRORS: dict[int, str] = {code: msg for code, msg in enumerate(VALUE_MESSAGES) if msg}
_ERRORS[STATE_NOT_FINITE] = "the network state became non-finite (overflow); state reset to 0"
_ERRORS[PRECONDITIONER_FAILED] = "no Cholesky factor of A D⁻¹ Aᵀ + δI (overflow in A?)"

_CONVERGED_STATUS = {OK: Status.OPTIMAL, ITERATION_LIMIT: Status.ITERATION_LIMIT,
                     INFEASIBLE: Status.INFEASIBLE}


def _info(rec: list[float]) -> dict[str, Any]:
    return {"eq_residual": rec[EQ_RESIDUAL], "box_violation": rec[BOX_VIOLATION],
            "stationarity": rec[STATIONARITY], "lambda_inf": rec[LAMBDA_INF],
            "network": "dense" if rec[DENSE] else "chapter"}


class _NetworkBackend(Backend):
    """State and workspace shared by the RNN backends: (x, λ), :meth:`state`, :meth:`reset`."""

    is_qp_solver = False

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        self._shape = (-1, -1)
        self._ws: Workspace = make_workspace(0, 0)
        self._omega0: np.ndarray | None = None

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the current state (x, λ) (λ in the chapter's scaling; y = 2λ)."""
        return self._ws.x.copy(), self._ws.lam.copy()

    def reset(self) -> None:
        """Return the state to x = 0, λ = 0 (the start of a run)."""
        self._omega0 = None
        self._ws.x[:] = 0.0
        self._ws.lam[:] = 0.0

    def _load_initial_state(self) -> None:
        x = self._ws.x
        x[:] = 0.0
        self._ws.lam[:] = 0.0
        if self._omega0 is not None:
            k = min(self._omega0.size, x.size)
            x[:k] = self._omega0[:k]

    def _write_settings(self, rec: np.ndarray) -> None:  # pragma: no cover
        raise NotImplementedError

    def _prepare(self, problem: qpsolvers.Problem) -> tuple[str | None, int]:
        """The structural defect of ``problem`` (or None) and the setup time (ns) spent on
        a new problem shape: new state and workspace, and a throw-away kernel call that
        compiles or loads it outside the timed solve."""
        defect = structure_defect(problem)
        if defect is not None:
            return defect, 0
        A = problem.A
        shape = (A.shape[1], A.shape[0])
        if shape == self._shape:
            return None, 0
        t0 = time.perf_counter_ns()
        n, m = shape
        self._shape = shape
        self._ws = make_workspace(n, m)
        self._write_settings(self._ws.record)
        self._load_initial_state()
        self._warm_kernel(problem)
        return None, time.perf_counter_ns() - t0

    def _warm_kernel(self, problem: qpsolvers.Problem) -> None:  # pragma: no cover
        raise NotImplementedError


class RNNBackend(_NetworkBackend):
    """The chapter's RNN (3.11a,b) running beside the robot, one control period per solve.

    Each :meth:`solve` integrates the network (*) over one control period dt with the step's
    data frozen, in ``substeps`` sub-steps of h = dt/substeps, and returns x at the end of the
    period (what the robot applies over the next period). Settings:

    - ``dt`` (s, 0.001): the control period; ``epsilon`` (s, 0.002): the network's ε.
    - ``substeps``: sub-steps per period; when not given, ⌈dt/(ε/80)⌉ (h = ε/80; 40 at the
      defaults).
    - ``integrator``: ``"expmid"`` (default) | ``"expeuler"`` | ``"euler"`` | ``"rk4"``
      (:mod:`~forceqp.solvers.rnn.integrators`).
    - ``lambda_leak`` ℓ (0: off) and ``lambda_clamp`` c (inf or 0: off): the wind-up remedies
      of :mod:`~forceqp.solvers.rnn.network`, both off so the chapter's network is shown as it is.
    - ``project_state`` (false): clip the carried x into each new box first (a departure from
      the printed network: by default a state outside a box that moved relaxes into it with
      e^{−t/ε}, as the continuous network does).

    Status: ``optimal`` when ‖Ax − b‖∞ ≤ check_tol and the box violation ≤ check_tol at the end
    of the period, else ``inaccurate``; ``iterations`` = sub-steps done.

    A dense P runs the projection network (**) (``info["network"] == "dense"``; the chapter's
    (*) otherwise): the same settings and schemes, the same equilibrium (the QP's KKT point),
    and a lag behind a moving optimum that grows with the conditioning of the Jacobi-scaled P
    (its slow modes ~ ε ρ̄/λ_min(D_P^{-1/2} P D_P^{-1/2}), :mod:`~forceqp.solvers.rnn.network`)
    as the chapter's grows with that of Ĵ.
    """

    name = "rnn"
    is_qp_solver = False
    SETTINGS = {
        "dt": 0.001,
        "epsilon": 0.002,
        "substeps": 40,
        "integrator": "expmid",
        "lambda_leak": 0.0,
        "lambda_clamp": math.inf,
        "project_state": False,
    }

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        s = self.settings
        if s["integrator"] not in INTEGRATORS:
            raise SettingError(
                f"setting 'integrator' of solver '{self.name}' must be one of "
                f"{', '.join(INTEGRATORS)}, got {s['integrator']!r}"
            )
        if not s["lambda_leak"] >= 0.0:
            raise SettingError(f"setting 'lambda_leak' of solver '{self.name}' must be >= 0")
        if math.isnan(s["lambda_clamp"]) or s["lambda_clamp"] < 0.0:
            raise SettingError(
                f"setting 'lambda_clamp' of solver '{self.name}' must be >= 0 (0 or inf: off)")
        dt, epsilon = s["dt"], s["epsilon"]
        if not (dt > 0.0 and math.isfinite(dt)):
            raise SettingError(f"setting 'dt' of solver '{self.name}' must be > 0, got {dt!r}")
        if not (epsilon > 0.0 and math.isfinite(epsilon)):
            raise SettingError(
                f"setting 'epsilon' of solver '{self.name}' must be > 0, got {epsilon!r}")
        if "substeps" in self.user_settings:
            substeps = int(s["substeps"])
            if substeps < 1:
                raise SettingError(f"setting 'substeps' of solver '{self.name}' must be >= 1")
        else:
            substeps = max(1, math.ceil(dt / (H_OVER_EPS * epsilon) - 1e-9))
        #: control period (s), network time constant ε (s), sub-steps per period
        self.dt, self.epsilon, self.substeps = float(dt), float(epsilon), substeps
        #: h/ε of one sub-step
        self.h_over_eps = self.dt / (substeps * self.epsilon)
        self._method = INTEGRATORS[s["integrator"]]
        self._leak = float(s["lambda_leak"])
        self._clamp = float(s["lambda_clamp"])
        self._project_state = bool(s["project_state"])

    def reset(self, omega0: np.ndarray | None = None) -> None:
        """Start a run from x = ω₀ (0 when None; the first len(ω₀) variables, the others —
        e.g. the relaxed problem's slacks — 0) and λ = 0.

        Before the first solve the shape is not known yet: ω₀ is kept and loaded when the
        first problem arrives (and again on a change of problem shape).
        """
        if omega0 is None:
            super().reset()
            return
        w = np.array(omega0, dtype=float).ravel()
        if not np.all(np.isfinite(w)):
            raise ValueError("reset: omega0 must be finite")
        self._omega0 = w
        self._load_initial_state()

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """Integrate the network over one control period; return x at its end."""
        defect, setup_ns = self._prepare(problem)
        if defect is not None:
            return invalid_problem(problem, defect)
        ws = self._ws
        t1 = time.perf_counter_ns()
        code = run_period(problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub,
                          ws.work)
        solve_ns = time.perf_counter_ns() - t1
        if code != OK:
            if code == STATE_NOT_FINITE:
                self.reset()
            return invalid_problem(problem, _ERRORS[code])
        rec = ws.record.tolist()
        tol = self.check_tol
        ok = rec[EQ_RESIDUAL] <= tol and rec[BOX_VIOLATION] <= tol
        return StepSolution(
            x=ws.x.copy(), status=Status.OPTIMAL if ok else Status.INACCURATE,
            iterations=self.substeps, y=ws.y.copy(), z_box=ws.z.copy(),
            solve_ns=solve_ns, setup_ns=setup_ns, info=_info(rec),
        )

    def _write_settings(self, rec: np.ndarray) -> None:
        rec[NSUB] = self.substeps
        rec[_H_OVER_EPS_FIELD] = self.h_over_eps
        rec[METHOD] = self._method
        rec[LEAK] = self._leak
        rec[CLAMP] = self._clamp
        rec[PROJECT_STATE] = float(self._project_state)

    def _warm_kernel(self, problem: qpsolvers.Problem) -> None:
        """Compile / load the kernel for these argument types: 0 sub-steps on a scratch
        workspace."""
        ws = make_workspace(*self._shape)
        self._write_settings(ws.record)
        ws.record[NSUB] = 0
        run_period(problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub, ws.work)


class RNNConvergedBackend(_NetworkBackend):
    """The RNN integrated to its fixed point each step: the QP optimum (Theorem 3.1).

    Runs :func:`~forceqp.solvers.rnn.converged.converge`. Settings: ``tol`` (1e-8; high
    profile 1e-10) on max(‖Ax − b‖∞, box violation, ‖x − π(λ)‖∞); ``max_substeps`` (20000,
    then status ``iteration_limit``); ``pseudo_step`` Δτ (1.0); ``precondition`` (true);
    ``check_every`` (5 sub-steps between residual and Farkas checks); ``warm_start`` (true:
    start from the previous step's state; after a step that did not converge λ is reset to 0
    so wind-up does not carry over).

    Convergence is linear and fast when the optimum is non-degenerate; where strict
    complementarity fails or the free columns of A lose rank it is slow and can hit
    ``max_substeps`` (the loop then falls back). A dense P runs the projection network (**) in
    pseudo-time (:mod:`~forceqp.solvers.rnn.converged`), with the same fixed point and more
    sub-steps the worse the Jacobi-scaled P is conditioned.
    """

    name = "rnn-converged"
    is_qp_solver = True
    SETTINGS = {
        "tol": 1e-8,
        "max_substeps": 20000,
        "pseudo_step": 1.0,
        "precondition": True,
        "check_every": 5,
        "warm_start": True,
    }
    PROFILE_SETTINGS = {"high": {"tol": 1e-10}}

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        s = self.settings
        if not s["tol"] > 0.0:
            raise SettingError(f"setting 'tol' of solver '{self.name}' must be > 0")
        if s["max_substeps"] < 1 or s["check_every"] < 1:
            raise SettingError(
                f"settings 'max_substeps' and 'check_every' of solver '{self.name}' must be >= 1")
        if not (s["pseudo_step"] > 0.0 and math.isfinite(s["pseudo_step"])):
            raise SettingError(f"setting 'pseudo_step' of solver '{self.name}' must be > 0")

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """Integrate the network in pseudo-time until the KKT residual is below ``tol``."""
        defect, setup_ns = self._prepare(problem)
        if defect is not None:
            return invalid_problem(problem, defect)
        ws = self._ws
        if not self.settings["warm_start"]:
            ws.x[:] = 0.0
            ws.lam[:] = 0.0
        t1 = time.perf_counter_ns()
        code = converge(problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub,
                        ws.work)
        solve_ns = time.perf_counter_ns() - t1
        if code in _ERRORS:
            if code == STATE_NOT_FINITE:
                self.reset()
            return invalid_problem(problem, _ERRORS[code])
        status = _CONVERGED_STATUS[code]
        rec = ws.record.tolist()
        sol = StepSolution(
            x=ws.x.copy(), status=status, iterations=int(rec[ITERATIONS]),
            y=ws.y.copy(), z_box=ws.z.copy(), solve_ns=solve_ns, setup_ns=setup_ns,
            info=_info(rec),
        )
        if status is not Status.OPTIMAL:
            ws.lam[:] = 0.0  # no wind-up carried into the next step
        return sol

    def _write_settings(self, rec: np.ndarray) -> None:
        s = self.settings
        rec[MAX_SUB] = s["max_substeps"]
        rec[DTAU] = s["pseudo_step"]
        rec[PRECOND] = float(bool(s["precondition"]))
        rec[TOL] = s["tol"]
        rec[CHECK_EVERY] = s["check_every"]

    def _warm_kernel(self, problem: qpsolvers.Problem) -> None:
        """Compile / load the kernel for these argument types: 1 sub-step on a scratch
        workspace."""
        ws = make_workspace(*self._shape)
        self._write_settings(ws.record)
        ws.record[MAX_SUB] = 1
        ws.record[TOL] = 1.0
        ws.record[CHECK_EVERY] = 1
        converge(problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub, ws.work)
