"""Registry of per-step backends.

One module per backend; each is imported only when asked for, so a missing optional package
removes one name from :func:`available` instead of breaking ``import forceqp``.

    >>> from forceqp import solvers
    >>> solvers.available()              # names whose dependency is installed
    >>> backend = solvers.make("osqp", profile="high", max_iter=4000)

``qpsolvers:<name>`` reaches any solver that qpsolvers reports installed.

The solver boundary is shared, not per backend: :mod:`.check` is the one check of the step
problem and the one error constructor (every backend), :mod:`.residual` the one residual
function, :mod:`.output` the one classification of a QP solver's answer (the loop's residual
check, confirmed infeasibility) used by every QP-solver backend, and :mod:`.native` the one
``solve()`` of the native adapters (check, native call, verdict, residual check, duals); no
backend module imports another backend's module.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any

from ..errors import SettingError, SolverUnavailableError, UnknownSolverError
from .base import CHECK_TOL, PROFILES, Backend, StepSolution, Status, box_violation, eq_residual
from .qpsolvers_ import QPSolversBackend

__all__ = [
    "Backend", "StepSolution", "Status", "CHECK_TOL", "PROFILES", "available", "make",
    "names", "backend_class", "eq_residual", "box_violation", "versions",
]

#: name → (module under forceqp.solvers, class name, PyPI package it needs or None)
_BACKENDS: dict[str, tuple[str, str, str | None]] = {
    "reference": ("reference", "ReferenceBackend", None),
    "rnn": ("rnn", "RNNBackend", None),
    "rnn-converged": ("rnn", "RNNConvergedBackend", None),
    "osqp": ("osqp_", "OSQPBackend", "osqp"),
    "proxqp": ("proxqp", "ProxQPBackend", "proxsuite"),
    "clarabel": ("clarabel_", "ClarabelBackend", "clarabel"),
    "pjmi": ("pjmi", "PJMIBackend", None),
    "pjmi-clip": ("pjmi", "PJMIClipBackend", None),
}

#: import name of each PyPI package
_IMPORT_NAME = {"osqp": "osqp", "proxsuite": "proxsuite", "clarabel": "clarabel"}

QPSOLVERS_PREFIX = "qpsolvers:"


def _has(package: str | None) -> bool:
    return package is None or importlib.util.find_spec(_IMPORT_NAME.get(package, package)) is not None


def _qpsolvers_names() -> list[str]:
    import qpsolvers

    return sorted(QPSOLVERS_PREFIX + s for s in qpsolvers.available_solvers)


def names() -> list[str]:
    """Every backend name forceqp knows, installed or not (qpsolvers: names only if installed)."""
    return sorted(_BACKENDS) + _qpsolvers_names()


def available() -> list[str]:
    """Names of the backends whose dependency is installed."""
    return sorted(n for n, (_, _, pkg) in _BACKENDS.items() if _has(pkg)) + _qpsolvers_names()


def backend_class(name: str) -> type[Backend]:
    """The Backend subclass behind ``name`` (raises :class:`UnknownSolverError`)."""
    if name.startswith(QPSOLVERS_PREFIX):
        sub = name[len(QPSOLVERS_PREFIX):]
        import qpsolvers

        if sub not in qpsolvers.available_solvers:
            raise UnknownSolverError(
                f"unknown solver '{name}': qpsolvers has no installed solver '{sub}'; "
                f"valid: {', '.join(available())}"
            )
        return QPSolversBackend
    if name not in _BACKENDS:
        raise UnknownSolverError(f"unknown solver '{name}'; valid: {', '.join(available())}")
    module, cls, pkg = _BACKENDS[name]
    if not _has(pkg):
        raise SolverUnavailableError(f"solver '{name}' needs the package '{pkg}' (pip install {pkg})")
    mod = importlib.import_module(f"{__name__}.{module}")
    return getattr(mod, cls)


def make(name: str, profile: str = "default", **settings: Any) -> Backend:
    """Build a backend by name with a settings profile and keyword settings.

    Raises:
        UnknownSolverError: ``name`` is not a backend (message lists the valid names).
        SettingError: unknown profile or setting (message lists the valid ones).
    """
    if profile not in PROFILES:
        raise SettingError(f"unknown profile '{profile}'; valid: {', '.join(PROFILES)}")
    cls = backend_class(name)
    if name.startswith(QPSOLVERS_PREFIX):
        return cls(name[len(QPSOLVERS_PREFIX):], profile=profile, **settings)
    return cls(profile=profile, **settings)


def versions() -> dict[str, str]:
    """Installed version of each solver package (PyPI name → version)."""
    from importlib import metadata

    out = {}
    for pkg in ("osqp", "proxsuite", "clarabel", "daqp", "quadprog", "piqp", "highspy", "qpsolvers", "cvxpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out
