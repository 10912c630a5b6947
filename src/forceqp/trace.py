"""The trace of a run: one row per control step, fixed columns (the core issue's contract).

The loop writes into a preallocated float array (:class:`TraceBuffer`); the
``pandas.DataFrame`` is built once, at the end of the run.
"""

from __future__ import annotations

import numpy as np
from numba import njit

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
           "fallback", "adapt_skipped", "contact_state", "solve_us", "step_us")
    )


#: The columns of the chapter's arm (7 joints, 4 lengths).
COLUMNS: tuple[str, ...] = columns()
COL = {name: i for i, name in enumerate(COLUMNS)}
THETA = slice(COL["theta_1"], COL["theta_7"] + 1)
DTHETA = slice(COL["dtheta_1"], COL["dtheta_7"] + 1)
POS = slice(COL["x"], COL["z"] + 1)
POS_D = slice(COL["x_d"], COL["z_d"] + 1)
A_HAT = slice(COL["a_hat_1"], COL["a_hat_4"] + 1)
INT_COLUMNS = ("fallback", "adapt_skipped", "contact_state")
STATUS_NAMES = ("optimal", "inaccurate", "infeasible", "iteration_limit", "error")
STATUS_CODE = {s: i for i, s in enumerate(STATUS_NAMES)}


@njit(cache=True)
def record_row(row, n, n_params, t, theta, omega, x, x_d, ori, f_meas, f_true, fd, kp, kd, p_hat,
               eqr, boxv, angle_v, vel_v, qdot_norm, qdot_err, status, fallback, skipped,
               contact_state, solve_us):
    """Write one row in the order of :func:`columns` (n, n_params); step_us is left to the caller."""
    row[0] = t
    for i in range(n):
        row[1 + i] = theta[i]
        row[1 + n + i] = omega[i]
    o = 1 + 2 * n
    for i in range(3):
        row[o + i] = x[i]
        row[o + 3 + i] = x_d[i]
    row[o + 6] = ori
    row[o + 7] = f_meas
    row[o + 8] = f_true
    row[o + 9] = fd
    row[o + 10] = kp
    row[o + 11] = kd
    o += 12
    for i in range(n_params):
        row[o + i] = p_hat[i]
    o += n_params
    row[o] = eqr
    row[o + 1] = boxv
    row[o + 2] = angle_v
    row[o + 3] = vel_v
    row[o + 4] = qdot_norm
    row[o + 5] = qdot_err
    row[o + 6] = status
    row[o + 7] = fallback
    row[o + 8] = skipped
    row[o + 9] = contact_state
    row[o + 10] = solve_us


class TraceBuffer:
    """Preallocated (steps × columns) float array; ``status`` stored as a code."""

    def __init__(self, steps: int, n: int = 7, n_params: int = 4) -> None:
        self.columns = columns(n, n_params)
        self.n, self.n_params = n, n_params
        self.data = np.zeros((steps, len(self.columns)))
        self.step_us = self.columns.index("step_us")
        self.rows = 0

    def to_frame(self):
        """The trace as a DataFrame with exactly :attr:`columns` (pandas imported here only)."""
        import pandas as pd

        data = self.data[: self.rows]
        cols = self.columns
        df = pd.DataFrame(data, columns=list(cols))
        codes = data[:, cols.index("status")].astype(int)
        df["status"] = pd.Categorical.from_codes(codes, categories=list(STATUS_NAMES)).astype(str)
        for c in INT_COLUMNS:
            df[c] = data[:, cols.index(c)].astype(np.int64)
        return df
