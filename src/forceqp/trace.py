"""The trace of a run: one row per control step, fixed columns (the core issue's contract).

The loop writes into a preallocated float array (:class:`TraceBuffer`); the
``pandas.DataFrame`` is built once, at the end of the run.
"""

from __future__ import annotations

import numpy as np

N = 7
COLUMNS: tuple[str, ...] = (
    ("t",)
    + tuple(f"theta_{i}" for i in range(1, N + 1))
    + tuple(f"dtheta_{i}" for i in range(1, N + 1))
    + ("x", "y", "z", "x_d", "y_d", "z_d", "ori_err_rad", "force_n", "force_true_n", "force_d_n",
       "kp_hat", "kd_hat")
    + tuple(f"a_hat_{i}" for i in range(1, 5))
    + ("eq_residual", "box_violation", "angle_violation", "velocity_violation", "status",
       "fallback", "adapt_skipped", "solve_us", "step_us")
)
COL = {name: i for i, name in enumerate(COLUMNS)}
THETA = slice(COL["theta_1"], COL["theta_7"] + 1)
DTHETA = slice(COL["dtheta_1"], COL["dtheta_7"] + 1)
POS = slice(COL["x"], COL["z"] + 1)
POS_D = slice(COL["x_d"], COL["z_d"] + 1)
A_HAT = slice(COL["a_hat_1"], COL["a_hat_4"] + 1)
INT_COLUMNS = ("fallback", "adapt_skipped")
STATUS_NAMES = ("optimal", "inaccurate", "infeasible", "iteration_limit", "error")
STATUS_CODE = {s: i for i, s in enumerate(STATUS_NAMES)}


class TraceBuffer:
    """Preallocated (steps × columns) float array; ``status`` stored as a code."""

    def __init__(self, steps: int) -> None:
        self.data = np.zeros((steps, len(COLUMNS)))
        self.rows = 0

    def to_frame(self):
        """The trace as a DataFrame with exactly :data:`COLUMNS` (pandas imported here only)."""
        import pandas as pd

        data = self.data[: self.rows]
        df = pd.DataFrame(data, columns=list(COLUMNS))
        codes = data[:, COL["status"]].astype(int)
        df["status"] = pd.Categorical.from_codes(codes, categories=list(STATUS_NAMES)).astype(str)
        for c in INT_COLUMNS:
            df[c] = data[:, COL[c]].astype(np.int64)
        return df
