"""Compare two bench summary.csv files on their non-timing columns.

    python benchmarks/compare_summaries.py NEW/summary.csv OLD/summary.csv [--rtol 1e-6] [--atol 1e-9]

Rows are matched on (scenario, solver, profile[, adaptation]); every column the two files share,
except the timing ones, is compared (numbers with rtol/atol, NaN equal to NaN; text exactly).
Prints each differing value and exits 1 when any differs.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd

TIMING = {"solve_us_median", "solve_us_p99", "solve_us_max", "setup_us", "step_us_median",
          "period_us_median", "deadline_misses"}


def differences(new: pd.DataFrame, old: pd.DataFrame, rtol: float, atol: float) -> list[tuple]:
    """(row key, column, old value, new value) for each value that differs."""
    key = [c for c in ("scenario", "solver", "profile", "adaptation") if c in new and c in old]
    both = new.merge(old, on=key, suffixes=("_new", "_old"))
    out = []
    for c in old.columns:
        if c in key or c in TIMING or f"{c}_new" not in both:
            continue
        x, y = both[f"{c}_new"], both[f"{c}_old"]
        if pd.api.types.is_numeric_dtype(y) and pd.api.types.is_numeric_dtype(x):
            a, b = x.to_numpy(float), y.to_numpy(float)
            same = np.isclose(a, b, rtol=rtol, atol=atol) | (np.isnan(a) & np.isnan(b))
        else:
            same = (x.astype(str) == y.astype(str)).to_numpy()
        for i in np.nonzero(~same)[0]:
            out.append((tuple(both[k].iloc[i] for k in key), c, y.iloc[i], x.iloc[i]))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("new")
    p.add_argument("old")
    p.add_argument("--rtol", type=float, default=1e-6)
    p.add_argument("--atol", type=float, default=1e-9)
    args = p.parse_args(argv)
    new, old = pd.read_csv(args.new), pd.read_csv(args.old)
    diff = differences(new, old, args.rtol, args.atol)
    print(f"{len(new)} / {len(old)} rows; {len(diff)} non-timing values differ "
          f"(rtol {args.rtol:g}, atol {args.atol:g})")
    for row, col, was, now in diff:
        print(f"  {'/'.join(map(str, row))} {col}: {was} -> {now}")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
