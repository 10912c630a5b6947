"""Success criteria and tolerances of a run, in one place (like qpbenchmark's ``Tolerance``).

Every module that judges a run reads them from here: :mod:`forceqp.bench.metrics` (violation steps,
settle band, deadline misses), :mod:`forceqp.bench.sweep` (success of a sample),
:mod:`forceqp.bench.robustness_report` (which criterion fails) and :mod:`forceqp.bench.claims` (bounds
kept). A run *succeeds* (robustness issue) when

    no error  ∧  not diverged  ∧  force RMSE < force_rmse_max_n  ∧  tangential RMSE < pos_rmse_max_m
    ∧  max joint-angle excess ≤ bound_tol  ∧  max joint-velocity excess ≤ bound_tol,

where the RMSEs are the steady-state ones of summary.csv and the excesses are over every step.
A missing or NaN number fails its criterion. Fallback steps are allowed (counted elsewhere).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

#: The criteria's names, in the order tables list them.
CRITERIA_NAMES: tuple[str, ...] = ("error", "diverged", "force", "tangential", "bounds")


def _number(row: Mapping[str, Any], key: str) -> float:
    try:
        return float(row.get(key))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


@dataclass(frozen=True)
class Criteria:
    """Thresholds of success and the tolerances the metrics count with.

    Attributes:
        bound_tol: a joint angle (rad) or velocity (rad/s) beyond its bound by more than this
            is a violation (summary ``violation_steps``, success, the "keeps every bound" claim).
        force_rmse_max_n: steady-state RMSE of F_true − F_d below which the force is tracked (N).
        pos_rmse_max_m: steady-state tangential RMSE below which the path is tracked (m).
        settle_band_m: band of ``settle_time_s`` on the tangential error (m).
        deadline_us: control-period budget at 1 kHz (µs); a step over it is a deadline miss.
    """

    bound_tol: float = 1e-6
    force_rmse_max_n: float = 1.0
    pos_rmse_max_m: float = 2e-3
    settle_band_m: float = 5e-3
    deadline_us: float = 1000.0

    def failed(self, row: Mapping[str, Any]) -> dict[str, bool]:
        """Which criterion a summary/sweep row fails, by :data:`CRITERIA_NAMES`."""
        err = row.get("error")
        error = isinstance(err, str) and err != ""
        div = _number(row, "diverged")
        return {
            "error": error,
            "diverged": bool(div) and not math.isnan(div),
            "force": not (_number(row, "force_rmse_n") < self.force_rmse_max_n),
            "tangential": not (_number(row, "pos_rmse_m") < self.pos_rmse_max_m),
            "bounds": not (_number(row, "max_angle_violation_rad") <= self.bound_tol
                           and _number(row, "max_velocity_violation_rad_s") <= self.bound_tol),
        }

    def success(self, row: Mapping[str, Any]) -> bool:
        """True when the row fails no criterion (module docstring)."""
        return not any(self.failed(row).values())

    def keeps_bounds(self, angle_excess: float, velocity_excess: float) -> bool:
        """Both maximal excesses within :attr:`bound_tol` (NaN is not within)."""
        return bool(angle_excess <= self.bound_tol and velocity_excess <= self.bound_tol)


#: The project's criteria (the bench's and the robustness issue's numbers).
CRITERIA = Criteria()
