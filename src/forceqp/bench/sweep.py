"""Monte Carlo sweep over the unknowns of the chapter's loop (robustness issue, ``forceqp sweep``).

The chapter's claim is robustness of the adaptive loop (3.9)–(3.11) to the unknown surface
stiffness k_p, damping k_d and link lengths a. A sweep draws N samples of the unknowns,

    k_p ~ log-uniform[500, 50 000] N/m,      k_d ~ U[5, 100] N·s/m,
    a_i ~ a_i⁰ + U[−0.03, 0.03] m (i = 1..4),  θ0_j ~ clip(θ0_j⁰ + U[−0.1, 0.1], θ_min, θ_max),
    σ (force-sensor noise, N) ~ U[0, 1],

on the chapter's ``iiwa-dh`` arm. On a URDF arm (n joints, n_params learnable joint-placement
components p) the true parameters move by the same *relative* spread instead,
p_i ~ p_i⁰ (1 + U[−0.08, 0.08]) (:data:`PARAM_REL_DELTA`: ±3 cm on the chapter's 0.36 m mean
length; multiplicative, so each component keeps its URDF sign and a zero stays zero), and θ0
has n entries. The sampled columns are :func:`sample_columns` (n, n_params)
(``length_i_true`` for i = 1..n_params, ``theta0_j`` for j = 1..n).

runs every sample with every listed backend (the controller's initial estimates K̂p(0),
K̂d(0), â(0) stay the scenario's: only the *truth* moves), and writes

- ``sweep.csv``: one row per (sample, solver) — ``sample`` (0-based), ``seed`` (the sample's own
  seed: it alone reproduces the sampled values and the sensor noise), the sampled values
  (:data:`SAMPLE_COLUMNS`), the ``summary.csv`` columns of :mod:`forceqp.bench.metrics`, then
  ``kp_err_rel_final``, ``kd_err_rel_final`` (|K̂ − k|/k at the end, against this sample's
  truth), ``diverged``, ``success`` and ``error`` (empty, or the exception that ended the task);
- ``robustness.csv``: per solver, n, successes, the success rate with its 95 % Wilson interval,
  errors, divergences, mean fallback steps, and the median and worst of each metric.

Success (:func:`is_success`, thresholds in :mod:`forceqp.bench.criteria`): the run finished (no
error, not diverged), the steady-state force RMSE (true contact force) is below
``force_rmse_max_n``, the steady-state tangential RMSE below ``pos_rmse_max_m``, and no joint
angle or velocity limit is violated by more than ``bound_tol`` at any step. Fallback steps of QP backends on
infeasible steps (3.10 has no solution) are allowed and counted separately.

Determinism. Sample i's seed is drawn from ``numpy.random.SeedSequence(seed).spawn(i + 1)[i]``
(equivalently ``SeedSequence(seed, spawn_key=(i,))``), so a sample does not depend on N, on the
executor or on the order of execution; a run is a pure function of (scenario, sample, solver,
profile, duration), and the rows are sorted by (sample, solver). The same seed therefore gives
the same rows on local processes and on a Dask cluster (timing columns aside).

Execution and storage are :mod:`forceqp.bench.runner`'s: each (sample, solver) is one task whose
record ``DIR/tasks/<sample>-<solver>.json`` holds its row and a fingerprint of the sweep's
configuration (scenario, seed, profile, accuracy); a rerun with the same arguments runs only
the tasks without a matching record. Tasks run in this process (``jobs = 1``), on local
processes (default: every core) or on a Dask cluster (``--scheduler tcp://host:port``). A task
that raises or kills its worker becomes a row with its ``error`` and the sweep goes on. The
final CSVs are written atomically.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import pandas as pd

from . import io as fio
from . import metrics, runner
from .criteria import CRITERIA
from ..errors import SettingError
from .io import atomic_write_text, check_writable_target, ensure_dir
from .provenance import build_meta, cpu_model, now_iso, throughput
from ..scenario import Scenario, load_scenario
from .sampling import (DAMPING_RANGE, LENGTH_DELTA, NOISE_RANGE, PARAM_REL_DELTA, STIFFNESS_RANGE,
                       THETA0_DELTA)
from ..loop import Simulation
from .accuracy import AccuracyObserver
from .. import solvers as registry
from .robustness_report import reading
from .. import adaptation

# --------------------------------------------------------------------------------------
# sampling




def sample_columns(n: int = 7, n_params: int = 4) -> tuple[str, ...]:
    """The sampled-value columns of sweep.csv for an arm with n joints, n_params parameters."""
    return (("stiffness_true", "damping_true")
            + tuple(f"length_{i}_true" for i in range(1, n_params + 1))
            + tuple(f"theta0_{j}" for j in range(1, n + 1))
            + ("noise_std",))


#: The sampled columns on the chapter's arm (7 joints, 4 lengths).
SAMPLE_COLUMNS: tuple[str, ...] = sample_columns()

#: Columns that measure time (they differ between runs and executors).
TIMING_COLUMNS = ("setup_us", "solve_us_median", "solve_us_p99", "solve_us_max",
                  "step_us_median", "period_us_median", "deadline_misses", "wall_s", "loop_s")


@dataclass(frozen=True)
class Sample:
    """One draw of the unknowns; ``seed`` alone reproduces it (:func:`sample_from_seed`)."""

    index: int
    seed: int
    stiffness: float
    damping: float
    lengths: tuple[float, ...]
    theta0: tuple[float, ...]
    noise_std: float

    def values(self) -> dict[str, float]:
        """The sampled values under their :data:`SAMPLE_COLUMNS` names."""
        out: dict[str, float] = {"stiffness_true": self.stiffness, "damping_true": self.damping}
        out.update({f"length_{i + 1}_true": v for i, v in enumerate(self.lengths)})
        out.update({f"theta0_{j + 1}": v for j, v in enumerate(self.theta0)})
        out["noise_std"] = self.noise_std
        return out

    def apply(self, scenario: Scenario) -> Scenario:
        """The scenario with this sample's truth (the estimates are left as they are).

        True k_p, k_d, lengths and θ0 are replaced; the force-sensor noise σ is added through
        the ``[faults]`` table (``force_noise_std``, its ``seed`` = this sample's seed), other
        faults of the scenario are kept.
        """
        robot = dataclasses.replace(scenario.robot, lengths=np.array(self.lengths),
                                    theta0=np.array(self.theta0))
        surface = dataclasses.replace(scenario.surface, stiffness=self.stiffness,
                                      damping=self.damping)
        faults = dataclasses.replace(scenario.faults, force_noise_std=self.noise_std,
                                     seed=self.seed)
        return dataclasses.replace(scenario, robot=robot, surface=surface, faults=faults)


def sample_seed(seed: int, index: int) -> int:
    """The seed of sample ``index``: 63 bits of ``SeedSequence(seed).spawn(index + 1)[index]``."""
    child = np.random.SeedSequence(int(seed), spawn_key=(int(index),))
    return int(child.generate_state(1, np.uint64)[0] >> np.uint64(1))


def sample_from_seed(scenario: Scenario, index: int, seed: int) -> Sample:
    """Draw the unknowns of one sample from its own seed (see the module docstring)."""
    rng = np.random.default_rng(seed)
    rb = scenario.robot
    lo, hi = np.log(STIFFNESS_RANGE[0]), np.log(STIFFNESS_RANGE[1])
    stiffness = float(np.exp(rng.uniform(lo, hi)))
    damping = float(rng.uniform(*DAMPING_RANGE))
    if rb.model == "iiwa-dh":
        lengths = rb.lengths + rng.uniform(-LENGTH_DELTA, LENGTH_DELTA, len(rb.lengths))
    else:
        lengths = rb.lengths * (1.0 + rng.uniform(-PARAM_REL_DELTA, PARAM_REL_DELTA, len(rb.lengths)))
    theta0 = np.clip(rb.theta0 + rng.uniform(-THETA0_DELTA, THETA0_DELTA, rb.n), rb.theta_min, rb.theta_max)
    noise = float(rng.uniform(*NOISE_RANGE))
    return Sample(index=int(index), seed=int(seed), stiffness=stiffness, damping=damping,
                  lengths=tuple(float(v) for v in lengths), theta0=tuple(float(v) for v in theta0),
                  noise_std=noise)


def draw_samples(scenario: Scenario, n: int, seed: int = 0) -> list[Sample]:
    """Samples 0..n−1 of a sweep with master seed ``seed``."""
    return [sample_from_seed(scenario, i, sample_seed(seed, i)) for i in range(n)]


# --------------------------------------------------------------------------------------
# one task = one (sample, solver) run


@dataclass(frozen=True)
class SweepTask:
    """Everything a worker needs for one (sample, solver) run (picklable; no file access)."""

    scenario: Scenario          # the base scenario (duration already applied)
    sample: Sample
    solver: str
    profile: str
    accuracy: bool = False      # run the per-step accuracy check against ``reference``
    law: str | None = None      # adaptation law replacing the scenario's own (None: its own)
    objective: str | None = None  # objective replacing the scenario's own (None: its own)

    @property
    def key(self) -> str:
        return (f"{self.sample.index}/{self.solver}" + (f"/{self.law}" if self.law else "")
                + (f"/~{self.objective}" if self.objective else ""))

    @property
    def record(self) -> str:
        """The task's record under the sweep folder."""
        law = f"+{runner.safe_name(self.law)}" if self.law else ""
        obj = f"_{runner.safe_name(self.objective)}" if self.objective else ""
        return f"tasks/{self.sample.index:06d}-{runner.safe_name(self.solver)}{law}{obj}.json"

    @property
    def adaptation(self) -> str:
        """The law this task runs."""
        return self.law or str(self.scenario.controller.adaptation)


def is_success(row: dict[str, Any]) -> bool:
    """Success of one run: :meth:`forceqp.bench.criteria.Criteria.success` with the project's
    criteria (finished, force and tangential RMSE under their thresholds, bounds kept)."""
    return CRITERIA.success(row)


def _base_row(task: SweepTask) -> dict[str, Any]:
    row: dict[str, Any] = {"sample": task.sample.index, "seed": task.sample.seed}
    row.update(task.sample.values())
    return row


def error_row(task: SweepTask, message: str) -> dict[str, Any]:
    """The row of a task that did not produce a trace (metrics NaN, ``error`` set)."""
    sc = task.scenario
    row = _base_row(task)
    row.update({"scenario": sc.name, "solver": task.solver, "profile": task.profile,
                "adaptation": task.adaptation,
                "objective": task.objective or str(sc.controller.objective), "task": sc.task, "dt": sc.dt, "duration": sc.duration, "diverged": 0,
                "success": 0, "error": message or "error"})
    return row


def run_task(task: SweepTask) -> dict[str, Any]:
    """Run one (sample, solver) and return its sweep.csv row. Never raises on a failed run:
    any exception becomes the row's ``error``."""

    t0 = time.perf_counter()
    try:
        sc = task.sample.apply(task.scenario).with_law(task.law).with_objective(task.objective)
        acc = None
        if task.accuracy:

            acc = AccuracyObserver(sc.steps)
        trace = Simulation(sc, task.solver, profile=task.profile).run(
            observer=acc, progress=lambda done, total: runner.report_steps(done))
        row = _base_row(task)
        accuracy = None if acc is None else {"sol_err": acc.sol_err, "obj_gap": acc.obj_gap}
        row.update(metrics.summarize(trace, metrics.scenario_info(sc), solver=task.solver,
                                     profile=task.profile, accuracy=accuracy,
                                     dynamics=metrics.dynamics_series(trace, sc)))
        kp, kd = float(row.get("kp_hat_final", math.nan)), float(row.get("kd_hat_final", math.nan))
        row["kp_err_rel_final"] = abs(kp - task.sample.stiffness) / task.sample.stiffness
        row["kd_err_rel_final"] = abs(kd - task.sample.damping) / task.sample.damping
        row["diverged"] = int(bool(trace.attrs.get("diverged", False)))
        row["loop_s"] = float(np.nansum(trace["period_us"].to_numpy(float)) * 1e-6)
        row["error"] = ""
    except Exception as exc:  # a failed run is data, not a crash of the sweep
        row = error_row(task, f"{type(exc).__name__}: {exc}")
    row["success"] = int(is_success(row))
    row["wall_s"] = time.perf_counter() - t0
    return row


def sweep_fingerprint(scenario: Scenario, seed: int, profile: str, accuracy: bool) -> str:
    """What a task's result depends on besides (sample index, solver)."""
    sc = runner.plain(scenario)
    sc.pop("source", None)
    return runner.fingerprint(sc, int(seed), profile, bool(accuracy))


# --------------------------------------------------------------------------------------
# tables


def sweep_columns(n: int = 7, n_params: int = 4) -> list[str]:
    """Column order of sweep.csv for an arm with n joints and n_params parameters."""
    cols = ["sample", "seed", *sample_columns(n, n_params)]
    for c in metrics.SUMMARY_COLUMNS:
        if c not in cols:
            cols.append(c)
    cols += ["kp_err_rel_final", "kd_err_rel_final", "diverged", "success", "error"]
    return cols


def sweep_table(rows: Iterable[dict[str, Any]], n: int = 7, n_params: int = 4):
    """The sweep.csv DataFrame: fixed columns (:func:`sweep_columns` (n, n_params)), sorted by
    (sample, solver, adaptation)."""

    cols = sweep_columns(n, n_params)
    df = pd.DataFrame(list(rows))
    for c in cols:
        if c not in df.columns:
            df[c] = np.nan
    df = df[cols]
    df["error"] = df["error"].fillna("").astype(str)
    for c in ("sample", "seed", "diverged", "success"):
        df[c] = df[c].astype("int64")
    return df.sort_values(["sample", "solver", "adaptation", "objective"],
                          kind="stable").reset_index(drop=True)


#: Metrics summarised in robustness.csv (median and worst); "worst" is the maximum.
ROBUSTNESS_METRICS: tuple[str, ...] = (
    "pos_rmse_m", "pos_err_max_m", "ori_rmse_rad", "force_rmse_n", "force_err_max_n",
    "settle_time_s", "max_angle_violation_rad", "max_velocity_violation_rad_s", "violation_steps",
    "infeasible_steps", "fallback_steps", "failures", "eq_residual_max", "solve_us_median",
    "solve_us_max", "step_us_median", "peak_qdot_norm", "kp_err_rel_final", "kd_err_rel_final",
    "lengths_err_final_m",
)


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion (z = Φ⁻¹(0.975))."""
    if n <= 0:
        return (math.nan, math.nan)
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact ends (no 1e-18 round-off)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


def robustness_table(sweep):
    """robustness.csv from a sweep DataFrame: one row per (solver, adaptation law, objective)
    (module docstring)."""

    if "adaptation" not in sweep.columns:  # a sweep table from before the laws: the chapter's law
        sweep = sweep.assign(adaptation="chapter")
    if "objective" not in sweep.columns:  # from before the objectives: the chapter's (3.6)
        sweep = sweep.assign(objective="velocity")
    out = []
    for (solver, law, obj), g in sweep.groupby(["solver", "adaptation", "objective"], sort=True):
        n, k = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(k, n)
        rec: dict[str, Any] = {
            "solver": solver, "adaptation": law, "objective": obj, "n": n, "successes": k, "success_rate": k / n if n else math.nan,
            "success_ci_low": lo, "success_ci_high": hi,
            "errors": int((g["error"] != "").sum()), "diverged": int(g["diverged"].sum()),
            "mean_fallback_steps": float(pd.to_numeric(g["fallback_steps"], errors="coerce").mean()),
        }
        for m in ROBUSTNESS_METRICS:
            v = pd.to_numeric(g[m], errors="coerce") if m in g else pd.Series(dtype=float)
            rec[f"{m}_median"] = float(v.median()) if v.notna().any() else math.nan
            rec[f"{m}_worst"] = float(v.max()) if v.notna().any() else math.nan
        out.append(rec)
    return pd.DataFrame(out)


@dataclass
class SweepResult:
    sweep: Any          # pandas DataFrame (sweep.csv)
    robustness: Any     # pandas DataFrame (robustness.csv)
    ran: int            # tasks run in this call
    reused: int         # tasks taken from DIR/tasks/
    steps_per_s: float = math.nan  # closed-loop steps per second per worker (meta.json throughput)


def _int_arg(value: Any, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise SettingError(f"--{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def run_sweep(scenario: Scenario | str, samples: int, solvers: Sequence[str], out: str | Path, *,
              duration: float | None = None, seed: int = 0, jobs: int | None = None,
              scheduler: str | None = None, profile: str = "default", quiet: bool = True,
              accuracy: bool = False, task_fn: Callable[[SweepTask], dict[str, Any]] = run_task,
              command: str | None = None, laws: Sequence[str] | None = None,
              objective_names: Sequence[str] | None = None) -> SweepResult:
    """Run a Monte Carlo sweep; write ``out/sweep.csv``, ``out/robustness.csv`` and
    ``out/READING.md`` (the generated reading, :mod:`forceqp.bench.robustness_report`).

    Args:
        scenario: a Scenario, shipped name or TOML path.
        samples: N ≥ 1 samples; solvers: backend names (validated before anything runs).
        out: output folder (created); per-task records go to ``out/tasks/``.
        duration: override the scenario's duration (s); seed: master seed.
        jobs: local worker processes (default: all cores; 1: in this process); scheduler:
            ``tcp://host:port`` of a Dask scheduler (then the tasks go to that cluster).
        accuracy: also run the per-step accuracy check against ``reference``
            (:class:`forceqp.bench.accuracy.AccuracyObserver`; it about doubles the cost). Without
            it the columns sol_err_median, sol_err_max and obj_gap_median are NaN.
        task_fn: the per-task function (a picklable top-level function; tests inject faults).
        command: the command line to quote in READING.md (default: rebuilt from the arguments).
        laws: adaptation laws to run every (sample, solver) with (None: the scenario's own;
            :mod:`forceqp.adaptation`); the law a row ran is its ``adaptation`` column.
        objective_names: objectives likewise (None: the scenario's own;
            :mod:`forceqp.control.objectives`); a row's is its ``objective`` column.

    Raises:
        ScenarioError, UnknownSolverError, SettingError, OutputError (nothing written then).
    """

    sc = load_scenario(scenario).with_overrides(duration=duration)
    samples = _int_arg(samples, "samples", 1)
    if not solvers:
        raise SettingError("no solvers given (--solvers NAME ...)")
    if len(set(solvers)) != len(solvers):
        raise SettingError(f"a solver is listed twice: {' '.join(solvers)}")
    for name in solvers:
        registry.make(name, profile=profile)  # unknown solver/profile → typed error

    law_list: list[str | None] = [None]
    if laws:
        if len(set(laws)) != len(laws):
            raise SettingError(f"a law is listed twice: {' '.join(laws)}")
        for law in laws:
            try:
                adaptation.get(law)
            except ValueError as exc:
                raise SettingError(f"--laws: {exc}") from None
        law_list = [None if law == sc.controller.adaptation else law for law in laws]
    obj_list: list[str | None] = [None]
    if objective_names:
        if len(set(objective_names)) != len(objective_names):
            raise SettingError(f"an objective is listed twice: {' '.join(objective_names)}")
        for name in objective_names:
            try:
                sc.with_objective(name)
            except ValueError as exc:
                raise SettingError(f"--objectives: {exc}") from None
        obj_list = [None if o == sc.controller.objective else o for o in objective_names]
    jobs = None if jobs is None else _int_arg(jobs, "jobs", 1)
    seed = _int_arg(seed, "seed", 0)
    out = Path(out)
    check_writable_target(out)
    runner.check_scheduler(scheduler)
    ensure_dir(out / "tasks")

    t_start = time.monotonic()
    started = now_iso()
    fp = sweep_fingerprint(sc, seed, profile, accuracy)
    store = runner.Store(out)
    tasks = [runner.Task(key=st.key, record=st.record, fingerprint=fp, spec=st, weight=sc.steps,
                         label=f"sample {st.sample.index} {st.solver}")
             for st in (SweepTask(sc, smp, name, profile, bool(accuracy), law, obj)
                        for smp in draw_samples(sc, samples, seed) for name in solvers
                        for law in law_list for obj in obj_list)]
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    for t in tasks:
        doc = store.load(t)
        if doc is not None and isinstance(doc.get("row"), dict):
            rows[t.key] = doc["row"]
        else:
            todo.append(t)

    def finish(t: runner.Task, row: dict[str, Any]) -> None:
        row.setdefault("success", int(is_success(row)))
        rows[t.key] = row
        store.save(t, {"row": row})

    progress = runner.Progress(todo, quiet=quiet)
    runner.execute(todo, task_fn, jobs=jobs, scheduler=scheduler, progress=progress, on_result=finish,
                   on_error=lambda t, msg: finish(t, error_row(t.spec, msg)))
    progress.close()
    sweep = sweep_table((rows[t.key] for t in tasks), sc.robot.n, len(sc.robot.lengths))
    rob = robustness_table(sweep)
    atomic_write_text(out / "sweep.csv", sweep.to_csv(index=False))
    atomic_write_text(out / "robustness.csv", rob.to_csv(index=False))
    if command is None:
        command = (f"forceqp sweep {scenario if isinstance(scenario, str) else sc.name} "
                   f"--samples {samples} --solvers {' '.join(solvers)}"
                   + (f" --laws {' '.join(laws)}" if laws else "")
                   + (f" --objectives {' '.join(objective_names)}" if objective_names else "")
                   + (f" --duration {duration:g}" if duration is not None else "")
                   + f" --seed {seed} --profile {profile} --out {out}")
    wall = time.monotonic() - t_start if todo else None
    atomic_write_text(out / "READING.md", reading(
        sweep, rob, command=command, scenario=sc.name, duration=sc.duration, wall_s=wall,
        machine=f"{cpu_model()}, {os.cpu_count()} cores" + (f", {jobs} jobs" if jobs else "")))
    rate = throughput((str(sc.plant.type), str(r["solver"]), int(r.get("steps", 0) or 0),
                       float(r.get("loop_s", math.nan))) for r in sweep.to_dict("records")
                      if str(r.get("error", "") or "") in ("", "nan"))
    fio.write_json(out / "meta.json", build_meta(command, started, {}, rate))
    return SweepResult(sweep, rob, ran=len(todo), reused=len(tasks) - len(todo),
                       steps_per_s=math.nan if rate is None else rate["all"])
