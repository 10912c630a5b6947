"""The trace of a run: one row per control step, fixed columns — the one trace contract.

:func:`columns` is the one column list; :class:`Recorder` owns a preallocated float array of
(steps × columns) and writes one row per step from the plant's reading, the applied ω, the
controller's :class:`~forceqp.control.record.StepRecord` and the loop's own measurements
(one compiled call, column offsets looked up by name once). The ``pandas.DataFrame`` is built
once, at the end of the run (:meth:`Recorder.to_frame`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..control.record import StepRecord
from ..plants.base import Sensed


def columns(n: int = 7, n_params: int = 4) -> tuple[str, ...]:
    """The trace columns for an arm with n joints and n_params learnable parameters, in order."""
    return (
        ("t",)
        + tuple(f"theta_{i}" for i in range(1, n + 1))
        + tuple(f"dtheta_{i}" for i in range(1, n + 1))
        + ("x", "y", "z", "x_d", "y_d", "z_d", "ori_err_rad", "force_n", "force_true_n", "force_d_n",
           "kp_hat", "kd_hat")
        + tuple(f"a_hat_{i}" for i in range(1, n_params + 1))
        + ("eq_residual", "box_violation", "angle_violation", "velocity_violation", "qdot_norm",
           "qdot_track_err", "status",
           "fallback", "adapt_skipped", "contact_state", "solve_us", "step_us", "period_us")
        + NORMAL_COLUMNS
    )


#: The normal estimate n̂ of the step (:mod:`forceqp.control.surface`), after the chapter's columns.
NORMAL_COLUMNS = ("n_hat_x", "n_hat_y", "n_hat_z")


#: The columns of the chapter's arm (7 joints, 4 lengths).
COLUMNS: tuple[str, ...] = columns()
#: Columns stored as integers in the frame.
INT_COLUMNS = ("fallback", "adapt_skipped", "contact_state")
#: ``status`` codes, in the order of :class:`~forceqp.solvers.base.Status`.
STATUS_NAMES = ("optimal", "inaccurate", "infeasible", "iteration_limit", "error")
STATUS_CODE = {s: i for i, s in enumerate(STATUS_NAMES)}
#: The scalar columns a row takes from one step, in the order of :meth:`Recorder.record`'s
#: scalar vector.
SCALAR_COLUMNS = ("t", "ori_err_rad", "force_n", "force_true_n", "force_d_n", "kp_hat", "kd_hat",
                  "eq_residual", "box_violation", "angle_violation", "velocity_violation",
                  "qdot_norm", "qdot_track_err", "status", "fallback", "adapt_skipped",
                  "contact_state", "solve_us", "step_us")


@njit(cache=True)
def _write_row(row, scalars, dest, theta, o_theta, omega, o_dtheta, x, o_x, x_d, o_xd, p_hat, o_p,
               n_hat, o_n):
    """row[dest[i]] = scalars[i]; the vectors at their first columns' offsets."""
    for i in range(dest.shape[0]):
        row[dest[i]] = scalars[i]
    for i in range(theta.shape[0]):
        row[o_theta + i] = theta[i]
        row[o_dtheta + i] = omega[i]
    for i in range(3):
        row[o_x + i] = x[i]
        row[o_xd + i] = x_d[i]
        row[o_n + i] = n_hat[i]
    for i in range(p_hat.shape[0]):
        row[o_p + i] = p_hat[i]


class Recorder:
    """Preallocated (steps × :func:`columns`) float array; ``status`` stored as a code."""

    def __init__(self, steps: int, n: int = 7, n_params: int = 4) -> None:
        self.columns = columns(n, n_params)
        self.n, self.n_params = n, n_params
        self.data = np.zeros((steps, len(self.columns)))
        col = {name: i for i, name in enumerate(self.columns)}
        self._dest = np.array([col[c] for c in SCALAR_COLUMNS], dtype=np.int64)
        self._scalars = np.zeros(len(SCALAR_COLUMNS))
        self._o = (col["theta_1"], col["dtheta_1"], col["x"], col["x_d"], col["a_hat_1"],
                   col["n_hat_x"])
        self.step_us, self.period_us = col["step_us"], col["period_us"]
        self.rows = 0

    def record(self, k: int, s: Sensed, omega: np.ndarray, r: StepRecord, angle_violation: float,
               velocity_violation: float, qdot_norm: float, qdot_track_err: float,
               step_us: float = 0.0) -> None:
        """Write row k: the reading ``s``, the applied ω, the step record ``r`` and the loop's
        measurements (the joint-limit violations, the measured joint speed, and the step's
        time, which the loop may also set afterwards with :meth:`set_step_us`)."""
        v = self._scalars
        v[0], v[1], v[2], v[3], v[4] = s.t, r.orientation_error, s.force, s.force_true, r.force_d
        v[5], v[6], v[7], v[8] = r.kp_hat, r.kd_hat, r.eq_residual, r.box_violation
        v[9], v[10], v[11], v[12] = angle_violation, velocity_violation, qdot_norm, qdot_track_err
        v[13], v[14], v[15] = STATUS_CODE[r.status.value], r.fell_back, r.adapt_skipped
        v[16], v[17], v[18] = r.contact_state, r.solve_ns * 1e-3, step_us
        o = self._o
        _write_row(self.data[k], v, self._dest, s.theta, o[0], omega, o[1], s.x, o[2], r.x_d, o[3],
                   r.params_hat, o[4], r.n_hat, o[5])
        self.rows = k + 1

    def set_step_us(self, k: int, step_us: float) -> None:
        """The step time of row k (µs), measured after the row was written."""
        self.data[k, self.step_us] = step_us

    def set_period_us(self, k: int, period_us: float) -> None:
        """The whole period of row k (µs): the step and the plant's step, measured after it."""
        self.data[k, self.period_us] = period_us

    def to_frame(self):
        """The trace as a DataFrame with exactly :attr:`columns` (pandas is imported here, at
        the end of a run, not with the loop: the core stays free of it)."""
        import pandas as pd

        data = self.data[: self.rows]
        cols = self.columns
        df = pd.DataFrame(data, columns=list(cols))
        codes = data[:, cols.index("status")].astype(int)
        df["status"] = pd.Categorical.from_codes(codes, categories=list(STATUS_NAMES)).astype(str)
        for c in INT_COLUMNS:
            df[c] = data[:, cols.index(c)].astype(np.int64)
        return df
