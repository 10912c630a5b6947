"""The control-side targets of issue 20 on the shipped Panda position-task circle.

    PYTHONPATH=src python benchmarks/objectives_targets.py [--duration S]
        [--objectives velocity kinetic repetitive manipulability] [--bounds none box]
        [--solvers qpsolvers:daqp clarabel proxqp osqp] [--fallback reference|lexicographic]
        [--out results/objectives/targets.csv]

Scenario ``panda-circle-kinetic`` (position task m = 3, 0.08 m circle at 0.6 rad/s, 15 N on a
known surface, 2 s plus two laps) with its objective replaced by each of ``--objectives``
(``repetitive`` with κ = 4 1/s, ``panda-circle-repetitive``'s gain) and its
``acceleration_bounds`` by each of ``--bounds`` (the Panda's published ā), one closed loop per
(objective, bounds, backend). Per run: the summary columns (:mod:`forceqp.bench.metrics`:
kinetic_energy_js, joint_drift_rad over one lap from the settle time, accel_max_rad_s2,
accel_violation_rad_s2, tangential and force RMSE after settle), and
``accel_violation_optimal`` = max(|θ̈_k,i| − ā_i, 0) over the steps whose backend said
``optimal`` and whose answer was applied (no fallback). Then the issue's checks, each a line:

- kinetic: kinetic_energy_js ≤ 0.6 × velocity's, per backend and bounds;
- repetitive: joint_drift_rad ≤ 1e-3 rad per lap;
- box: accel_violation_optimal = 0 (to 1e-9 rad/s²: a solver's tolerance) on every backend;
- box: pos_rmse_m and pos_err_max_m after settle ≤ 2 × the unbounded run's;
- every objective: force_rmse_n ≤ 0.01 N.

``--fallback lexicographic``: on the steps where the loop falls back (an infeasible step:
the equality misses the box), apply the lexicographic compromise of the general objective —
min ‖Aω − b‖² over the box (scipy's bounded least squares), then min ½ωᵀPω + qᵀω over its
minimisers {ω in the box : Aω = Aω₁} (DAQP) — instead of the reference's compromise, whose
second stage is min ωᵀω whatever the objective until the reference's dense path lands.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import pathlib
import time

import numpy as np

import qpsolvers
from scipy.optimize import lsq_linear

from forceqp import solvers
from forceqp.bench import metrics
from forceqp.solvers.base import StepSolution, Status
from forceqp.loop import Simulation
from forceqp.scenario import load_scenario

GAINS = {"repetitive": 4.0}
COLUMNS = ("objective", "bounds", "solver", "kinetic_energy_js", "joint_drift_rad", "accel_max_rad_s2",
           "accel_violation_rad_s2", "accel_violation_optimal", "pos_rmse_m", "pos_err_max_m",
           "force_rmse_n", "solve_us_median", "failures", "fallback_steps", "wall_s")


class LexicographicCompromise:
    """The fallback of ``--fallback lexicographic`` (module docstring)."""

    name = "lexicographic"

    def __init__(self) -> None:
        self.qp = solvers.make("qpsolvers:daqp", profile="high")

    def reset(self) -> None:
        """Stateless."""

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        A, b, lb, ub = problem.A, problem.b, problem.lb, problem.ub
        first = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-13).x
        second = qpsolvers.Problem(problem.P, problem.q, None, None, A, A @ first, lb, ub)
        sol = self.qp.solve(second)
        x = sol.x if sol.status is Status.OPTIMAL else first
        return StepSolution(np.array(x, float), Status.INFEASIBLE)


def run(objective: str, bounds: str, solver: str, duration: float | None,
        fallback: str = "reference") -> dict:
    base = load_scenario("panda-circle-kinetic").with_overrides(duration=duration)
    ct = dataclasses.replace(base.controller, objective=objective, acceleration_bounds=bounds,
                             objective_gain=GAINS.get(objective, base.controller.objective_gain))
    sc = dataclasses.replace(base, controller=ct)
    t0 = time.perf_counter()
    fb = LexicographicCompromise() if fallback == "lexicographic" else fallback
    trace = Simulation(sc, solver, fallback=fb).run()
    wall = time.perf_counter() - t0
    info = metrics.scenario_info(sc)
    row = metrics.summarize(trace, info, solver=solver, profile="default",
                            dynamics=metrics.dynamics_series(trace, sc))
    omega = trace[metrics.joint_columns(trace, "dtheta_")].to_numpy()
    acc = np.abs(np.diff(omega, axis=0, prepend=np.zeros((1, omega.shape[1])))) / sc.dt
    ok = (trace["status"].to_numpy() == "optimal") & (trace["fallback"].to_numpy() == 0)
    limits = np.asarray(sc.robot.acceleration_limits, float)
    excess = (acc - limits[None, :])[ok]
    out = {c: row[c] for c in COLUMNS if c in row}
    out.update(objective=objective, bounds=bounds, solver=solver, wall_s=wall,
               accel_violation_optimal=max(float(excess.max()), 0.0) if excess.size else math.nan)
    return out


def checks(rows: list[dict]) -> list[str]:
    by = {(r["objective"], r["bounds"], r["solver"]): r for r in rows}
    lines = []
    for (obj, bnd, sol), r in sorted(by.items()):
        v = by.get(("velocity", bnd, sol))
        if obj == "kinetic" and v is not None:
            ratio = r["kinetic_energy_js"] / v["kinetic_energy_js"]
            lines.append(f"kinetic energy {sol} bounds={bnd}: {r['kinetic_energy_js']:.4g} J·s = "
                         f"{ratio:.3f} x velocity's {v['kinetic_energy_js']:.4g} "
                         f"({'ok' if ratio <= 0.6 else 'MISSED'} <= 0.6)")
        if obj == "repetitive":
            d = r["joint_drift_rad"]
            lines.append(f"drift per lap {sol} bounds={bnd}: {d:.3g} rad "
                         f"({'ok' if d <= 1e-3 else 'MISSED'} <= 1e-3)")
        if bnd == "box":
            lines.append(f"box {obj} {sol}: max |θ̈| − ā over optimal steps {r['accel_violation_optimal']:.3g} "
                         f"rad/s² ({'ok' if r['accel_violation_optimal'] <= 1e-9 else 'MISSED'}), "
                         f"all steps {r['accel_violation_rad_s2']:.3g}")
            u = by.get((obj, "none", sol))
            if u is not None:
                q1 = r["pos_rmse_m"] / u["pos_rmse_m"]
                q2 = r["pos_err_max_m"] / u["pos_err_max_m"]
                lines.append(f"box {obj} {sol}: tracking after settle RMSE {r['pos_rmse_m']:.3g} m "
                             f"({q1:.3f} x unbounded), max {r['pos_err_max_m']:.3g} m ({q2:.3f} x) "
                             f"({'ok' if max(q1, q2) <= 2.0 else 'MISSED'} <= 2)")
        lines.append(f"force {obj} {sol} bounds={bnd}: RMSE {r['force_rmse_n']:.3g} N "
                     f"({'ok' if r['force_rmse_n'] <= 0.01 else 'MISSED'} <= 0.01)")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--objectives", nargs="+", default=["velocity", "kinetic", "repetitive", "manipulability"])
    ap.add_argument("--bounds", nargs="+", default=["none", "box"])
    ap.add_argument("--solvers", nargs="+", default=["qpsolvers:daqp", "clarabel", "proxqp", "osqp"])
    ap.add_argument("--fallback", default="reference", choices=("reference", "lexicographic"))
    ap.add_argument("--out", default="results/objectives/targets.csv")
    a = ap.parse_args()
    rows = []
    for obj in a.objectives:
        for bnd in a.bounds:
            for sol in a.solvers:
                rows.append(run(obj, bnd, sol, a.duration, a.fallback))
                print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                               for k, v in rows[-1].items()), flush=True)
    out = pathlib.Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(COLUMNS))
        w.writeheader()
        w.writerows(rows)
    for line in checks(rows):
        print(line)


if __name__ == "__main__":
    main()
