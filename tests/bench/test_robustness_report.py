"""The generated reading of a sweep states the numbers of its rows."""

import numpy as np
import pandas as pd

from forceqp.bench.robustness_report import failing, reading
from forceqp.bench.sweep import robustness_table


def synthetic_sweep():
    rows = []
    for i, kp in enumerate([1000.0, 4500.0, 4600.0, 20000.0]):
        for solver in ("reference", "pjmi"):
            ok = solver == "reference" and 4000 <= kp < 5000
            rows.append({
                "sample": i, "seed": i, "solver": solver, "stiffness_true": kp, "steps": 1000,
                "force_rmse_n": 0.5 if ok else 5.0,
                "pos_rmse_m": 1e-6 if solver == "reference" else (np.nan if kp > 1e4 else 1e-6),
                "max_angle_violation_rad": 0.0,
                "max_velocity_violation_rad_s": 0.0 if solver == "reference" else 3.0,
                "infeasible_steps": 7 if solver == "reference" else 0, "fallback_steps": 7,
                "diverged": int(solver == "pjmi" and kp > 1e4), "success": int(ok), "error": "",
            })
    return pd.DataFrame(rows)


def test_criteria_and_reading_numbers():
    sweep = synthetic_sweep()
    fails = failing(sweep)
    ref = sweep["solver"] == "reference"
    assert fails[ref]["force"].sum() == 2 and fails[~ref]["bounds"].sum() == 4
    assert fails[~ref]["diverged"].sum() == 1
    for col in ("pos_err_max_m", "ori_rmse_rad", "force_err_max_n", "settle_time_s"):
        sweep[col] = 0.0
    rob = robustness_table(sweep)
    text = reading(sweep, rob, command="forceqp sweep x", scenario="circle", duration=10.0,
                   wall_s=12.0, machine="m")
    assert "| reference | 2/4 |" in text and "| pjmi | 0/4 |" in text
    assert "its successes have k_p in 4500–4600 N/m" in text
    assert "1 runs diverge, all with k_p ≥ 20000 N/m" in text
    assert "12 s wall on m" in text
    # the explanations are computed from the rows: no fixed "Why" text
    assert "## Why" not in text
    assert "- **reference**: force fails most (2 of 4 samples; all failures: force 2)." in text
    assert "- **pjmi**: force fails most (4 of 4 samples; all failures: diverged 1, force 4, " in text
    assert "bounds 4" in text
    # and they follow the rows: make pjmi keep its bounds and track force -> another sentence
    sweep2 = sweep.copy()
    p = sweep2["solver"] == "pjmi"
    sweep2.loc[p, "max_velocity_violation_rad_s"] = 0.0
    sweep2.loc[p, "force_rmse_n"] = 0.1
    text2 = reading(sweep2, robustness_table(sweep2), command="c", scenario="circle", duration=10.0)
    assert "- **pjmi**: diverged fails most (1 of 4 samples" in text2
