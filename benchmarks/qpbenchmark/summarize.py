"""Facts from a forceqp_steps results CSV that qpbenchmark's report does not print.

    python benchmarks/qpbenchmark/summarize.py [results/qpbenchmark/forceqp_steps.csv]

Prints, per solver and settings: the median and p90 runtime (µs) over the feasible problems,
the share of feasible problems solved within qpbenchmark's tolerance of those settings, and
the infeasible problems a solver reported as solved (with their primal residuals).
"""

from __future__ import annotations

import sys

import pandas as pd

#: qpbenchmark's primal / dual / gap tolerances per settings (qpbenchmark/test_set.py).
TOL = {"default": 1.0, "low_accuracy": 1e-3, "mid_accuracy": 1e-6, "high_accuracy": 1e-9}


def main(path: str = "results/qpbenchmark/forceqp_steps.csv") -> int:
    df = pd.read_csv(path)
    df["infeasible"] = df.problem.str.endswith("_infeasible")
    n_problems = df.problem.nunique()
    n_bad = df.drop_duplicates("problem").infeasible.sum()
    print(f"{path}: {n_problems} problems ({n_problems - n_bad} feasible, {n_bad} infeasible), "
          f"{df.solver.nunique()} solvers, {df.settings.nunique()} settings, {len(df)} rows")
    feas = df[~df.infeasible].copy()
    tol = feas.settings.map(TOL)
    feas["ok"] = (feas.found & (feas.primal_residual < tol) & (feas.dual_residual < tol)
                  & (feas.duality_gap < tol))
    g = feas.groupby(["solver", "settings"])
    table = pd.DataFrame({
        "median_us": g.runtime.median() * 1e6,
        "p90_us": g.runtime.quantile(0.9) * 1e6,
        "feasible_solved_%": 100 * g.ok.mean(),
    }).round(1)
    print("\nFeasible problems:")
    print(table.unstack("settings").to_string())
    print("\nMedian runtime (us), default settings, fastest first:")
    order = table.xs("default", level="settings").median_us.sort_values()
    print(", ".join(f"{s} {v:g}" for s, v in order.items()))
    wrong = df[df.infeasible & df.found]
    print(f"\nInfeasible problems reported solved: {len(wrong)}")
    if len(wrong):
        print(wrong[["problem", "solver", "settings", "primal_residual"]].to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:2]))
