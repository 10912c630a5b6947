"""The loop's fallback: what is applied when a QP-solver backend's answer cannot be used.

A fallback is any object with ``solve(problem) -> StepSolution``. By name:

- ``"reference"`` (default): the reference's lexicographic least-squares compromise inside the
  box (min ‖Aω − b‖², then min ωᵀω on its minimisers), which is the QP's solution when the step
  is feasible and the closest feasible motion when it is not
  (:func:`forceqp.solvers.reference.least_squares_in_box`);
- any other backend name: that backend (built once, ``profile`` as given), its answer applied.
"""

from __future__ import annotations

from typing import Any, Callable

import qpsolvers

from . import make
from .base import Backend, StepSolution
from .reference import least_squares_in_box


class CompromiseFallback:
    """The least-squares compromise of the reference solver, stateless."""

    name = "reference"

    def __init__(self) -> None:
        self._solve: Callable[[qpsolvers.Problem], StepSolution] = least_squares_in_box

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        return self._solve(problem)

    def reset(self) -> None:
        """Stateless."""


def make_fallback(fallback: str | Backend | Any, profile: str = "default") -> Any:
    """The fallback object for a name or an object with ``solve`` (returned as it is)."""
    if hasattr(fallback, "solve"):
        return fallback
    if fallback == "reference":
        return CompromiseFallback()
    return make(str(fallback), profile=profile)
