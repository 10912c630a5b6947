"""A warm-start track in qpbenchmark's terms: the recorded closed-loop sequences solved in order.

Run (from the repository root, forceqp and its test extras installed)::

    python benchmarks/qpbenchmark/warm_track.py

writes ``results/qpbenchmark/warm_track.csv`` (one row per solver, settings and step) and
``results/qpbenchmark/warm_track.md`` (the report). qpbenchmark calls each solver cold, once
per problem (``forceqp_steps.py`` next to this file). Here each solver solves every recorded
sequence (``benchmarks/data/<scenario>.npz``: the shipped scenarios' closed loops with
``reference`` in the loop, :mod:`sequences`) step after step with its own persistent state
and warm start, as in the loop — forceqp's backends through their ``Backend`` objects, DAQP's
own API as the yardstick (``daqp-native``), and qpsolvers' ``solve_problem`` path (cold by
design) for comparison. Setup and solve are timed apart (``StepSolution.setup_ns``,
``solve_ns``); the first step of each sequence is the cold one.

Metrics, in qpbenchmark's vocabulary (its report's definitions, with these choices):

- settings: forceqp's profiles ``default`` and ``high``; the tolerance ``tol`` of a profile is
  the loop's check tolerance (:data:`forceqp.solvers.base.CHECK_TOL`: 1e-4, 1e-7);
- *success rate*: the share of steps where the solver says ``optimal`` and its primal
  residual, dual residual and duality gap (qpsolvers' ``Solution`` formulas, from the
  solver's multipliers) are each at most ``tol`` (a solver that gives no multipliers is
  judged on the primal residual alone; the report says which);
- *correct rate*: the share of steps answered correctly against the recording: on a
  feasible step (the recording's ``optimal``) ``optimal`` with ‖x − x*‖∞ ≤ 1e-6; on an
  infeasible step any status but ``optimal``;
- shifted geometric means (qpbenchmark's ``shgeom``, shift 10) of the solve time in µs (a
  step not solved counts the 1 kHz period, 1000 µs) and of the primal residual (floored at
  ``tol``, and ``tol`` on a step not solved, as qpbenchmark counts them), each as a ratio to
  the best solver of the same settings;
- per solver: median, p99 and worst solve time (µs), the setup time (µs, summed over the
  sequences' first steps), and deadline misses at 1 kHz (steps whose solve alone takes more
  than the 1000 µs period).

The report's last section compares the ranking by solve time with the cold ranking of
qpbenchmark's own results (``results/qpbenchmark/forceqp_steps.csv``), computed from both
files.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import qpsolvers
from qpbenchmark.shgeom import shgeom

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

from forceqp.bench import io as fio  # noqa: E402
from forceqp.bench.provenance import cpu_model  # noqa: E402
from forceqp.control.problem import StepProblemBuffer  # noqa: E402
from forceqp.scenario import load_scenario  # noqa: E402
from forceqp.solvers.base import CHECK_TOL, Status  # noqa: E402
from sequences import DAQP_NATIVE, SCENARIOS, load_sequence, make_backend  # noqa: E402

#: Solvers of the track (forceqp's persistent backends, the yardstick, qpsolvers' cold path).
SOLVERS = (DAQP_NATIVE, "reference", "osqp", "proxqp", "clarabel", "qpsolvers:daqp",
           "qpsolvers:quadprog", "qpsolvers:piqp")
PROFILES = ("default", "high")
PERIOD_US = 1000.0
X_TOL = 1e-6
SHIFT = 10.0
OUT_CSV = ROOT / "results/qpbenchmark/warm_track.csv"
OUT_MD = ROOT / "results/qpbenchmark/warm_track.md"
COLD_CSV = ROOT / "results/qpbenchmark/forceqp_steps.csv"


def residuals(problem: qpsolvers.Problem, x: np.ndarray, y, z) -> tuple[float, float, float]:
    """(primal residual, dual residual, duality gap) by qpsolvers' ``Solution`` (NaN for the
    dual ones without multipliers)."""
    sol = qpsolvers.Solution(problem)
    sol.found, sol.x = True, np.asarray(x, float)
    sol.y = np.zeros(0) if problem.A is None else (None if y is None else np.asarray(y, float))
    sol.z = np.zeros(0)
    sol.z_box = None if z is None else np.asarray(z, float)
    primal = float(sol.primal_residual())
    if sol.y is None or sol.z_box is None:
        return primal, math.nan, math.nan
    return primal, float(sol.dual_residual()), float(sol.duality_gap())


def run_solver(name: str, profile: str, seq: dict, scenario: str) -> list[dict]:
    """One solver on one sequence, in order, persistent; a row per step."""
    P, q, A, b, lb, ub = (seq[k] for k in ("P", "q", "A", "b", "lb", "ub"))
    K, m, n = A.shape
    eps = load_scenario(scenario).controller.epsilon
    backend = make_backend(name, seq["dt"], eps, profile)
    buf = StepProblemBuffer(m, n)
    pr = buf.problem
    pr.P[:] = P[0]
    pr.q[:] = q[0]
    backend.reset()
    rows = []
    feasible = seq["status"] == "optimal"
    for k in range(K):
        buf.update(A[k], b[k], lb[k], ub[k])
        t0 = time.perf_counter_ns()
        sol = backend.solve(pr)
        call_ns = time.perf_counter_ns() - t0
        found = sol.status is Status.OPTIMAL
        primal, dual, gap = residuals(pr, sol.x[:n], sol.y, sol.z_box) if found else (math.nan,) * 3
        err = float(np.max(np.abs(sol.x[:n] - seq["x"][k])))
        rows.append(dict(solver=name, settings=profile, scenario=scenario, step=k,
                         feasible=bool(feasible[k]), found=found, status=sol.status.value,
                         solve_us=sol.solve_ns * 1e-3, setup_us=sol.setup_ns * 1e-3,
                         call_us=call_ns * 1e-3, primal_residual=primal, dual_residual=dual,
                         duality_gap=gap, x_err=err))
    return rows


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, settings): the track's metrics (module docstring)."""
    out = []
    for (solver, settings), g in df.groupby(["solver", "settings"], sort=False):
        tol = CHECK_TOL[settings]
        has_duals = bool(g.loc[g.found, "dual_residual"].notna().all()) and bool(g.found.any())
        ok = g.found & (g.primal_residual <= tol)
        if has_duals:
            ok &= (g.dual_residual <= tol) & (g.duality_gap.abs() <= tol)
        correct = np.where(g.feasible, g.found & (g.x_err <= X_TOL), ~g.found)
        solve = g.solve_us.to_numpy()
        warm = g[g.step > 0]
        out.append(dict(
            solver=solver, settings=settings, steps=len(g),
            success_rate=float(ok.mean()), correct_rate=float(np.mean(correct)),
            duals=has_duals,
            shgeom_runtime=float(shgeom(np.where(g.found, solve, PERIOD_US), SHIFT)),
            shgeom_primal=float(shgeom(np.maximum(np.where(g.found, g.primal_residual.fillna(tol), tol),
                                                  tol), SHIFT)),
            solve_us_median=float(np.median(warm.solve_us)), solve_us_p99=float(np.percentile(warm.solve_us, 99)),
            solve_us_max=float(warm.solve_us.max()), setup_us=float(g.setup_us.sum()),
            deadline_misses=int((g.solve_us > PERIOD_US).sum()),
        ))
    s = pd.DataFrame(out)
    for col in ("shgeom_runtime", "shgeom_primal"):
        s[col + "_ratio"] = s[col] / s.groupby("settings")[col].transform("min")
    return s


def cold_ranking(path: Path) -> pd.DataFrame | None:
    """qpbenchmark's own results: median runtime (µs) over the feasible problems, per solver, at
    its ``default`` settings."""
    if not path.is_file():
        return None
    df = pd.read_csv(path)
    df = df[(df.settings == "default") & ~df.problem.str.endswith("_infeasible")]
    return (df.groupby("solver").runtime.median() * 1e6).sort_values().rename("cold_median_us").reset_index()


def _fmt(v: float) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if not math.isfinite(v):
        return "–"
    return f"{v:.3g}"


def report(summary: pd.DataFrame, df: pd.DataFrame, cold: pd.DataFrame | None, command: str,
           wall_s: float) -> str:
    """The Markdown report: every number from ``summary``, ``df`` and ``cold``."""
    scen = ", ".join(dict.fromkeys(df.scenario))
    n_steps = int(df[(df.solver == df.solver.iloc[0]) & (df.settings == df.settings.iloc[0])].shape[0])
    n_feas = int(df[(df.solver == df.solver.iloc[0]) & (df.settings == df.settings.iloc[0])].feasible.sum())
    lines = [
        "# Warm-start track: forceqp's recorded closed-loop sequences, solved in order",
        "",
        f"Generated by `{command}` ({wall_s:.0f} s wall, {cpu_model()}). Definitions: the module "
        "docstring of `benchmarks/qpbenchmark/warm_track.py`.",
        "",
        f"{n_steps} steps per solver and settings ({n_feas} feasible, {n_steps - n_feas} infeasible) "
        f"from the sequences of {scen}.",
        "",
    ]
    cols = ["solver", "success_rate", "correct_rate", "duals", "shgeom_runtime_ratio", "shgeom_primal_ratio",
            "solve_us_median", "solve_us_p99", "solve_us_max", "setup_us", "deadline_misses"]
    for settings in dict.fromkeys(summary.settings):
        s = summary[summary.settings == settings].sort_values("shgeom_runtime")
        lines += [f"## Settings `{settings}` (tol {CHECK_TOL[settings]:g})", "",
                  "| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
        for _, r in s.iterrows():
            lines.append("| " + " | ".join(_fmt(r[c]) if c != "solver" else f"`{r[c]}`" for c in cols) + " |")
        lines.append("")
    lines += ["## Cold (qpbenchmark) against warm (this track)", "",
              f"The cold column is qpbenchmark's own run (`{COLD_CSV.relative_to(ROOT)}`: its sample of "
              "the same closed loops, one cold `solve_problem` call per problem, median over its feasible "
              "problems at its `default` settings); the warm column is this track's `default` settings. "
              "The two were measured in different runs, so their ratio mixes persistence and warm start "
              "with the load of two moments; the ranks are what to compare.", ""]
    warm = summary[summary.settings == "default"].set_index("solver")
    if cold is None or cold.empty:
        lines.append(f"No qpbenchmark results at `{COLD_CSV.relative_to(ROOT)}`.")
    else:
        lines.append("| solver | cold median µs (qpbenchmark, `default`) | warm median µs (this track) | "
                     "cold / warm | cold rank | warm rank |")
        lines.append("| --- | --- | --- | --- | --- | --- |")
        warm_pick = {}
        for s in cold.solver:
            native = s if s in warm.index and s != "daqp" else None
            key = native or (DAQP_NATIVE if s == "daqp" else None) or (f"qpsolvers:{s}" if f"qpsolvers:{s}" in warm.index else None)
            if key is not None:
                warm_pick[s] = key
        ranked_cold = [s for s in cold.solver if s in warm_pick]
        ranked_warm = sorted(ranked_cold, key=lambda s: warm.loc[warm_pick[s], "solve_us_median"])
        for s in ranked_cold:
            c = float(cold.set_index("solver").loc[s, "cold_median_us"])
            w = float(warm.loc[warm_pick[s], "solve_us_median"])
            lines.append(f"| {s} (warm: `{warm_pick[s]}`) | {_fmt(c)} | {_fmt(w)} | {_fmt(c / w)} | "
                         f"{ranked_cold.index(s) + 1} | {ranked_warm.index(s) + 1} |")
        moved = [s for s in ranked_cold if ranked_cold.index(s) != ranked_warm.index(s)]
        ratios = {s: float(cold.set_index("solver").loc[s, "cold_median_us"]) / float(warm.loc[warm_pick[s], "solve_us_median"])
                  for s in ranked_cold}
        best = max(ratios, key=ratios.get)
        least = min(ratios, key=ratios.get)
        lines += ["", f"Of the {len(ranked_cold)} solvers in both, {len(moved)} change rank between the cold and the "
                  f"warm ordering ({', '.join(moved) if moved else 'none'}); persistence and warm start "
                  f"speed `{best}` up the most ({_fmt(ratios[best])}× from cold to warm median) and "
                  f"`{least}` the least ({_fmt(ratios[least])}×). Solvers only in this track: "
                  f"{', '.join(f'`{s}`' for s in warm.index if s not in warm_pick.values())}."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS))
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--steps", type=int, default=None, help="first steps of each sequence (default: all)")
    ap.add_argument("--csv", default=str(OUT_CSV))
    ap.add_argument("--md", default=str(OUT_MD))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    for scenario in args.scenarios:
        seq = load_sequence(scenario, args.steps)
        for name in args.solvers:
            for profile in PROFILES:
                if name == DAQP_NATIVE and profile != "default":
                    continue
                rows += run_solver(name, profile, seq, scenario)
                print(f"{scenario} {name} {profile}", file=sys.stderr)
    df = pd.DataFrame(rows)
    summary = summarize(df)
    fio.write_csv(args.csv, df)
    command = "python benchmarks/qpbenchmark/warm_track.py" + (" " + " ".join(argv) if argv else "")
    text = report(summary, df, cold_ranking(COLD_CSV), command, time.perf_counter() - t0)
    fio.atomic_write_text(args.md, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
