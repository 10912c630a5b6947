"""The backend interface: what every per-step solver receives and returns.

A backend is a small stateful object (persistent native solver, warm start, or the RNN's
(ω, λ) state) built once per run by :func:`forceqp.solvers.make`. Per control step the loop
calls :meth:`Backend.solve` with the step problem (a ``qpsolvers.Problem``, see
:mod:`forceqp.control.problem`) and gets a :class:`StepSolution`. Nothing outside a backend module
knows a solver's native API.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

import numpy as np
import qpsolvers

from ..errors import SettingError
from .residual import residuals

#: Absolute tolerance of the loop's own check of a QP backend's output (equality residual
#: and box violation, both ∞-norm), per settings profile.
CHECK_TOL: dict[str, float] = {"default": 1e-4, "high": 1e-7}

PROFILES: tuple[str, ...] = ("default", "high")


class Status(str, enum.Enum):
    """Outcome of one solve, shared by all backends."""

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    ERROR = "error"

    def __str__(self) -> str:
        return self.value


@dataclass
class StepSolution:
    """What a backend returns for one step problem.

    Attributes:
        x: the joint velocities ω (rad/s), shape (n,); finite even on failure (zeros when
            the backend produced nothing usable).
        status: the backend's verdict, mapped to :class:`Status`.
        iterations: solver iterations (RNN sub-steps for the RNN); 0 when not reported.
        y: equality multipliers λ (shape (m,)) in the convention
            ``P x + q + Aᵀ y + z_box = 0``, when the backend has them.
        z_box: box multipliers (shape (n,)), positive where the upper bound is active and
            negative where the lower bound is, same convention; None when not available.
        solve_ns: time of the solver call alone (ns).
        setup_ns: one-off setup time (ns) spent in this call (0 on warm steps).
    """

    x: np.ndarray
    status: Status
    iterations: int = 0
    y: np.ndarray | None = None
    z_box: np.ndarray | None = None
    solve_ns: int = 0
    setup_ns: int = 0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def found(self) -> bool:
        """True when the backend claims an optimal solution."""
        return self.status is Status.OPTIMAL


def eq_residual(problem: qpsolvers.Problem, x: np.ndarray) -> float:
    """‖A x − b‖∞ (0 when the problem has no equality rows; inf when x is not finite), by
    :func:`.residual.residuals`."""
    if problem.A is None:
        return 0.0 if np.all(np.isfinite(x)) else np.inf
    x = np.asarray(x, dtype=float)
    inf = np.full(x.shape[0], np.inf)
    return float(residuals(np.asarray(problem.A, float), np.asarray(problem.b, float), -inf, inf, x)[0])


def box_violation(problem: qpsolvers.Problem, x: np.ndarray) -> float:
    """max(0, lb − x, x − ub)∞ (a missing bound is ±inf; inf when x is not finite), by
    :func:`.residual.residuals`."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    lb = np.full(n, -np.inf) if problem.lb is None else np.asarray(problem.lb, float)
    ub = np.full(n, np.inf) if problem.ub is None else np.asarray(problem.ub, float)
    return float(residuals(np.zeros((0, n)), np.zeros(0), lb, ub, x)[1])


class Backend:
    """Base class of every backend.

    Subclasses set :attr:`name`, :attr:`SETTINGS` (name → default value) and, if they map
    the settings profiles, :attr:`PROFILE_SETTINGS` (profile → overrides), and implement
    :meth:`solve` (and :meth:`reset` when they keep state).

    ``is_qp_solver`` is True for backends that claim to solve (3.10) exactly: the loop
    replaces their output by the least-squares fallback when their status is not
    ``optimal`` or its own residual check fails. The chapter's methods (``rnn``,
    ``pjmi``, ``pjmi-clip``) set it False and are applied as they are.
    """

    name: ClassVar[str] = ""
    is_qp_solver: ClassVar[bool] = True
    SETTINGS: ClassVar[Mapping[str, Any]] = {}
    PROFILE_SETTINGS: ClassVar[Mapping[str, Mapping[str, Any]]] = {}

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        if profile not in PROFILES:
            raise SettingError(
                f"unknown profile '{profile}' for solver '{self.name}'; valid: {', '.join(PROFILES)}"
            )
        unknown = sorted(set(settings) - set(self.SETTINGS))
        if unknown:
            valid = ", ".join(sorted(self.SETTINGS)) or "(none)"
            raise SettingError(
                f"unknown setting(s) {', '.join(unknown)} for solver '{self.name}'; valid: {valid}"
            )
        self.profile = profile
        self.check_tol = CHECK_TOL[profile]
        merged = dict(self.SETTINGS)
        merged.update(self.PROFILE_SETTINGS.get(profile, {}))
        for key, value in settings.items():
            merged[key] = _coerce(self.name, key, value, self.SETTINGS[key])
        self.user_settings = dict(settings)
        self.settings = merged

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:  # pragma: no cover
        raise NotImplementedError

    def reset(self) -> None:
        """Forget warm-start or dynamic state (start of a new run)."""


def _coerce(solver: str, key: str, value: Any, default: Any) -> Any:
    """Convert a setting value (possibly a CLI string) to the type of its default."""
    if default is None or isinstance(value, type(default)) and not isinstance(value, str):
        return value
    if isinstance(default, bool):
        if isinstance(value, str):
            low = value.strip().lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
        elif isinstance(value, (int, np.integer)):
            return bool(value)
        raise SettingError(f"setting '{key}' of solver '{solver}' wants true/false, got {value!r}")
    if isinstance(default, int):
        try:
            return int(value)
        except (TypeError, ValueError):
            raise SettingError(
                f"setting '{key}' of solver '{solver}' wants an integer, got {value!r}"
            ) from None
    if isinstance(default, float):
        try:
            out = float(value)
        except (TypeError, ValueError):
            raise SettingError(
                f"setting '{key}' of solver '{solver}' wants a number, got {value!r}"
            ) from None
        return out
    if isinstance(default, str):
        return str(value)
    return value
