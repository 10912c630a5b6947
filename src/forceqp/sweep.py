"""Monte Carlo sweep over the unknowns of the chapter's loop (robustness issue, ``forceqp sweep``).

The chapter's claim is robustness of the adaptive loop (3.9)–(3.11) to the unknown surface
stiffness k_p, damping k_d and link lengths a. A sweep draws N samples of the unknowns,

    k_p ~ log-uniform[500, 50 000] N/m,      k_d ~ U[5, 100] N·s/m,
    a_i ~ a_i⁰ + U[−0.03, 0.03] m (i = 1..4),  θ0_j ~ clip(θ0_j⁰ + U[−0.1, 0.1], θ_min, θ_max),
    σ (force-sensor noise, N) ~ U[0, 1],

runs every sample with every listed backend (the controller's initial estimates K̂p(0),
K̂d(0), â(0) stay the scenario's: only the *truth* moves), and writes

- ``sweep.csv``: one row per (sample, solver) — ``sample`` (0-based), ``seed`` (the sample's own
  seed: it alone reproduces the sampled values and the sensor noise), the sampled values
  (:data:`SAMPLE_COLUMNS`), the ``summary.csv`` columns of :mod:`forceqp.metrics`, then
  ``kp_err_rel_final``, ``kd_err_rel_final`` (|K̂ − k|/k at the end, against this sample's
  truth), ``diverged``, ``success`` and ``error`` (empty, or the exception that ended the task);
- ``robustness.csv``: per solver, n, successes, the success rate with its 95 % Wilson interval,
  errors, divergences, mean fallback steps, and the median and worst of each metric.

Success (:func:`is_success`): the run finished (no error, not diverged), the steady-state force
RMSE (true contact force) < 1 N, the steady-state tangential RMSE < 2 mm, and no joint angle or
velocity limit violated by more than 1e-6 at any step. Fallback steps of QP backends on
infeasible steps (3.10 has no solution) are allowed and counted separately.

Determinism. Sample i's seed is drawn from ``numpy.random.SeedSequence(seed).spawn(i + 1)[i]``
(equivalently ``SeedSequence(seed, spawn_key=(i,))``), so a sample does not depend on N, on the
executor or on the order of execution; a run is a pure function of (scenario, sample, solver,
profile, duration), and the rows are sorted by (sample, solver). The same seed therefore gives
the same rows on local processes and on a Dask cluster (timing columns aside).

Execution goes through :class:`concurrent.futures.Executor`: a local ``ProcessPoolExecutor``
on all cores by default, or a Dask ``distributed`` client's ``get_executor()`` with
``--scheduler tcp://host:port``. At most ``jobs`` tasks are in flight at a time. Each finished
task is stored atomically in ``DIR/tasks/`` (temporary file, then ``os.replace``) with a
fingerprint of the sweep's configuration; a rerun with the same arguments skips every stored
(sample, solver) pair. A task that raises becomes a row with its ``error``; a task that kills its
worker (``BrokenProcessPool``) is isolated — the tasks that were in flight are rerun one by one
in fresh single-worker pools, the culprit becomes an error row, and the sweep goes on in a new
pool. The final CSVs are written atomically too.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import hashlib
import json
import math
import os
import shlex
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .errors import ForceQPError, OutputError, SettingError
from .scenario import Scenario, load_scenario

# --------------------------------------------------------------------------------------
# sampling

STIFFNESS_RANGE = (500.0, 50_000.0)   # N/m, log-uniform
DAMPING_RANGE = (5.0, 100.0)          # N s/m, uniform
LENGTH_DELTA = 0.03                   # m, ± around the scenario's true lengths
THETA0_DELTA = 0.1                    # rad, ± per joint, clipped inside the limits
NOISE_RANGE = (0.0, 1.0)              # N, force-sensor noise σ

SAMPLE_COLUMNS: tuple[str, ...] = (
    ("stiffness_true", "damping_true")
    + tuple(f"length_{i}_true" for i in range(1, 5))
    + tuple(f"theta0_{j}" for j in range(1, 8))
    + ("noise_std",)
)

#: Success thresholds (see :func:`is_success`).
FORCE_RMSE_MAX_N = 1.0
POS_RMSE_MAX_M = 2e-3
LIMIT_TOL = 1e-6

#: Columns that measure time (they differ between runs and executors).
TIMING_COLUMNS = ("setup_us", "solve_us_median", "solve_us_p99", "solve_us_max",
                  "step_us_median", "deadline_misses", "wall_s")


@dataclass(frozen=True)
class Sample:
    """One draw of the unknowns; ``seed`` alone reproduces it (:func:`sample_from_seed`)."""

    index: int
    seed: int
    stiffness: float
    damping: float
    lengths: tuple[float, float, float, float]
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
    lengths = rb.lengths + rng.uniform(-LENGTH_DELTA, LENGTH_DELTA, 4)
    theta0 = np.clip(rb.theta0 + rng.uniform(-THETA0_DELTA, THETA0_DELTA, 7), rb.theta_min, rb.theta_max)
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
    """Everything a worker needs (picklable; no file access on the worker)."""

    scenario: Scenario          # the base scenario (duration already applied)
    sample: Sample
    solver: str
    profile: str
    fingerprint: str
    accuracy: bool = False      # run the per-step accuracy check against ``reference``

    @property
    def key(self) -> tuple[int, str]:
        return (self.sample.index, self.solver)


def _metric_columns() -> tuple[str, ...]:
    from . import metrics

    return tuple(metrics.SUMMARY_COLUMNS)


def _summary(trace: Any, scenario: Scenario, solver: str, profile: str,
             accuracy: Any = None) -> dict[str, Any]:
    """The summary.csv row of a trace, from :func:`forceqp.metrics.summarize`."""
    from . import metrics

    acc = None if accuracy is None else {"sol_err": accuracy.sol_err, "obj_gap": accuracy.obj_gap}
    return dict(metrics.summarize(trace, metrics.scenario_info(scenario), solver=solver,
                                  profile=profile, accuracy=acc))


def is_success(row: dict[str, Any]) -> bool:
    """Success of one run (module docstring): finished, force RMSE < 1 N, tangential RMSE
    < 2 mm, no joint angle/velocity limit violated by more than 1e-6."""
    if row.get("error") or row.get("diverged"):
        return False

    def val(k: str) -> float:
        v = row.get(k)
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan

    f, p = val("force_rmse_n"), val("pos_rmse_m")
    av, vv = val("max_angle_violation_rad"), val("max_velocity_violation_rad_s")
    return bool(f < FORCE_RMSE_MAX_N and p < POS_RMSE_MAX_M and av <= LIMIT_TOL and vv <= LIMIT_TOL)


def _base_row(task: SweepTask) -> dict[str, Any]:
    row: dict[str, Any] = {"sample": task.sample.index, "seed": task.sample.seed}
    row.update(task.sample.values())
    return row


def error_row(task: SweepTask, message: str) -> dict[str, Any]:
    """The row of a task that did not produce a trace (metrics NaN, ``error`` set)."""
    sc = task.scenario
    row = _base_row(task)
    row.update({"scenario": sc.name, "solver": task.solver, "profile": task.profile,
                "task": sc.task, "dt": sc.dt, "duration": sc.duration, "diverged": 0,
                "success": 0, "error": message or "error"})
    return row


def run_task(task: SweepTask) -> dict[str, Any]:
    """Run one (sample, solver) and return its sweep.csv row. Never raises on a failed run:
    any exception becomes the row's ``error``."""
    from .loop import Simulation

    t0 = time.perf_counter()
    try:
        sc = task.sample.apply(task.scenario)
        acc = None
        if task.accuracy:
            from .accuracy import AccuracyObserver

            acc = AccuracyObserver(sc.steps)
        trace = Simulation(sc, task.solver, profile=task.profile).run(observer=acc)
        row = _base_row(task)
        row.update(_summary(trace, sc, task.solver, task.profile, acc))
        kp, kd = float(row.get("kp_hat_final", math.nan)), float(row.get("kd_hat_final", math.nan))
        row["kp_err_rel_final"] = abs(kp - task.sample.stiffness) / task.sample.stiffness
        row["kd_err_rel_final"] = abs(kd - task.sample.damping) / task.sample.damping
        row["diverged"] = int(bool(trace.attrs.get("diverged", False)))
        row["error"] = ""
    except Exception as exc:  # a failed run is data, not a crash of the sweep
        row = error_row(task, f"{type(exc).__name__}: {exc}")
    row["success"] = int(is_success(row))
    row["wall_s"] = time.perf_counter() - t0
    return row


# --------------------------------------------------------------------------------------
# storage


def _fingerprint(scenario: Scenario, seed: int, profile: str, accuracy: bool) -> str:
    """Hash of everything a task's result depends on besides (sample index, solver)."""

    def plain(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, (np.floating, np.integer)):
            return v.item()
        return v

    d = plain(dataclasses.asdict(scenario))
    d.pop("source", None)
    from . import __version__

    blob = json.dumps({"scenario": d, "seed": int(seed), "profile": profile,
                       "accuracy": bool(accuracy), "version": __version__},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _task_path(out: Path, key: tuple[int, str]) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in key[1])
    return out / "tasks" / f"{key[0]:06d}-{safe}.json"


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`forceqp.io.atomic_write_text`: temporary
    file in the same folder, fsync, then ``os.replace``)."""
    from .io import atomic_write_text

    atomic_write_text(path, text)


def _store(out: Path, task: SweepTask, row: dict[str, Any]) -> None:
    doc = {"fingerprint": task.fingerprint, "sample": task.sample.index, "solver": task.solver,
           "row": row}
    write_atomic(_task_path(out, task.key), json.dumps(doc, allow_nan=True))


def _load(out: Path, task: SweepTask) -> dict[str, Any] | None:
    p = _task_path(out, task.key)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if (not isinstance(doc, dict) or doc.get("fingerprint") != task.fingerprint
            or doc.get("sample") != task.sample.index or doc.get("solver") != task.solver):
        return None
    row = doc.get("row")
    return row if isinstance(row, dict) else None


# --------------------------------------------------------------------------------------
# tables


def sweep_columns() -> list[str]:
    """Column order of sweep.csv."""
    cols = ["sample", "seed", *SAMPLE_COLUMNS]
    for c in _metric_columns():
        if c not in cols:
            cols.append(c)
    cols += ["kp_err_rel_final", "kd_err_rel_final", "diverged", "success", "error"]
    return cols


def sweep_table(rows: Iterable[dict[str, Any]]):
    """The sweep.csv DataFrame: fixed columns, sorted by (sample, solver)."""
    import pandas as pd

    cols = sweep_columns()
    df = pd.DataFrame(list(rows))
    for c in cols:
        if c not in df.columns:
            df[c] = np.nan
    df = df[cols]
    df["error"] = df["error"].fillna("").astype(str)
    for c in ("sample", "seed", "diverged", "success"):
        df[c] = df[c].astype("int64")
    return df.sort_values(["sample", "solver"], kind="stable").reset_index(drop=True)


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
    """robustness.csv from a sweep DataFrame: one row per solver (module docstring)."""
    import pandas as pd

    out = []
    for solver, g in sweep.groupby("solver", sort=True):
        n, k = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(k, n)
        rec: dict[str, Any] = {
            "solver": solver, "n": n, "successes": k, "success_rate": k / n if n else math.nan,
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


# --------------------------------------------------------------------------------------
# execution


def _limit_threads() -> None:
    """One BLAS/OpenMP thread per worker process (tasks are single-threaded, workers = cores)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


class _Progress:
    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.quiet, self.done = total, quiet, 0
        self.t0 = time.monotonic()
        self.tty = sys.stderr.isatty()
        self.every = max(1, total // 50)

    def step(self, task: SweepTask, row: dict[str, Any]) -> None:
        self.done += 1
        if self.quiet:
            return
        if not self.tty and self.done % self.every and self.done != self.total:
            return
        el = time.monotonic() - self.t0
        rem = el / self.done * (self.total - self.done)
        tag = " ERROR" if row.get("error") else ""
        msg = (f"sweep {self.done}/{self.total}  sample {task.sample.index} {task.solver}{tag}  "
               f"elapsed {el:6.0f} s  remaining ~{rem:6.0f} s")
        print(("\r" + msg) if self.tty else msg, end="" if self.tty else "\n", file=sys.stderr,
              flush=True)

    def close(self) -> None:
        if self.tty and not self.quiet and self.total:
            print(file=sys.stderr, flush=True)


def _run_in_pool(make_executor: Callable[[], cf.Executor], tasks: list[SweepTask], jobs: int,
                 task_fn: Callable[[SweepTask], dict[str, Any]],
                 finish: Callable[[SweepTask, dict[str, Any]], None]
                 ) -> tuple[list[SweepTask], list[SweepTask]]:
    """Run ``tasks`` on a fresh executor with at most ``jobs`` in flight.

    Returns ``(suspects, unstarted)``: empty lists when everything finished; after a process
    pool broke, the tasks that were in flight then (one of them killed its worker) and the
    tasks not submitted yet. Every other task has been passed to ``finish``.
    """
    queue = list(reversed(tasks))
    inflight: dict[cf.Future, SweepTask] = {}
    broken: list[SweepTask] = []
    ex = make_executor()
    try:
        while queue or inflight:
            while queue and len(inflight) < jobs:
                t = queue.pop()
                try:
                    inflight[ex.submit(task_fn, t)] = t
                except BrokenProcessPool:  # the pool is gone; in-flight futures fail with it
                    queue.append(t)
                    if not inflight:
                        broken.append(queue.pop())
                    break
            if not inflight:
                break
            done, _ = cf.wait(list(inflight), return_when=cf.FIRST_COMPLETED)
            for fut in done:
                t = inflight.pop(fut)
                try:
                    row = fut.result()
                except BrokenProcessPool:
                    broken.append(t)
                    continue
                except Exception as exc:  # raised on the worker or lost with it (Dask)
                    row = error_row(t, f"{type(exc).__name__}: {exc}")
                finish(t, row)
            if broken:
                for fut, t in inflight.items():  # they fail with the pool (or just finished)
                    try:
                        finish(t, fut.result())
                    except BrokenProcessPool:
                        broken.append(t)
                    except Exception as exc:
                        finish(t, error_row(t, f"{type(exc).__name__}: {exc}"))
                inflight.clear()
                break
    finally:
        try:
            ex.shutdown(wait=True, cancel_futures=True)
        except TypeError:  # distributed's ClientExecutor.shutdown(wait) has no cancel_futures
            ex.shutdown(wait=True)
    unstarted = [t for t in reversed(queue) if t not in broken]
    return broken, unstarted


def execute(tasks: Sequence[SweepTask], *, jobs: int | None, scheduler: str | None,
            task_fn: Callable[[SweepTask], dict[str, Any]],
            finish: Callable[[SweepTask, dict[str, Any]], None]) -> None:
    """Run every task through a ``concurrent.futures.Executor`` (see the module docstring)."""
    if not tasks:
        return
    if scheduler:
        from distributed import Client

        try:
            client = Client(scheduler, timeout="30s")
        except Exception as exc:
            raise OutputError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None
        try:
            threads = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
            limit = jobs or max(2, 2 * threads)
            suspects, unstarted = _run_in_pool(lambda: client.get_executor(pure=False), list(tasks),
                                               limit, task_fn, finish)
            for t in suspects + unstarted:  # a Dask executor does not break like a process pool
                finish(t, error_row(t, "task lost by the Dask executor"))
        finally:
            client.close()
        return
    _limit_threads()
    jobs = jobs or os.cpu_count() or 1
    pending = list(tasks)
    while pending:
        suspects, pending = _run_in_pool(lambda: cf.ProcessPoolExecutor(max_workers=jobs), pending,
                                         jobs, task_fn, finish)
        for t in suspects:  # isolate the task that killed its worker: rerun each one alone
            again, _ = _run_in_pool(lambda: cf.ProcessPoolExecutor(max_workers=1), [t], 1,
                                    task_fn, finish)
            if again:
                finish(t, error_row(t, "BrokenProcessPool: the worker process died while running "
                                       "this task (killed or crashed)"))


@dataclass
class SweepResult:
    sweep: Any          # pandas DataFrame (sweep.csv)
    robustness: Any     # pandas DataFrame (robustness.csv)
    ran: int            # tasks run in this call
    reused: int         # tasks taken from DIR/tasks/


def run_sweep(scenario: Scenario | str, samples: int, solvers: Sequence[str], out: str | Path, *,
              duration: float | None = None, seed: int = 0, jobs: int | None = None,
              scheduler: str | None = None, profile: str = "default", quiet: bool = True,
              accuracy: bool = False, task_fn: Callable[[SweepTask], dict[str, Any]] = run_task,
              command: str | None = None) -> SweepResult:
    """Run a Monte Carlo sweep; write ``out/sweep.csv``, ``out/robustness.csv`` and
    ``out/READING.md`` (the generated reading, :mod:`forceqp.robustness_report`).

    Args:
        scenario: a Scenario, shipped name or TOML path.
        samples: N ≥ 1 samples; solvers: backend names (validated before anything runs).
        out: output folder (created); per-task results go to ``out/tasks/``.
        duration: override the scenario's duration (s); seed: master seed.
        jobs: local worker processes (default: all cores); scheduler: ``tcp://host:port`` of a
            Dask scheduler (then the tasks go to that cluster).
        accuracy: also run the per-step accuracy check against ``reference``
            (:class:`forceqp.accuracy.AccuracyObserver`; it about doubles the cost). Without
            it the columns sol_err_median, sol_err_max and obj_gap_median are NaN.
        task_fn: the per-task function (a picklable top-level function; tests inject faults).
        command: the command line to quote in READING.md (default: rebuilt from the arguments).

    Raises:
        ScenarioError, UnknownSolverError, SettingError, OutputError (nothing written then).
    """
    from . import solvers as registry

    sc = load_scenario(scenario).with_overrides(duration=duration)
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise SettingError(f"--samples must be an integer >= 1, got {samples!r}")
    if not solvers:
        raise SettingError("no solvers given (--solvers NAME ...)")
    if len(set(solvers)) != len(solvers):
        raise SettingError(f"a solver is listed twice: {' '.join(solvers)}")
    for name in solvers:
        registry.make(name, profile=profile)  # unknown solver/profile → typed error
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer))
                             or jobs < 1):
        raise SettingError(f"--jobs must be an integer >= 1, got {jobs!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SettingError(f"--seed must be an integer >= 0, got {seed!r}")
    out = Path(out)
    _prepare_out(out)

    t_start = time.monotonic()
    fp = _fingerprint(sc, seed, profile, accuracy)
    tasks = [SweepTask(sc, smp, name, profile, fp, bool(accuracy))
             for smp in draw_samples(sc, int(samples), int(seed)) for name in solvers]
    rows: dict[tuple[int, str], dict[str, Any]] = {}
    todo = []
    for t in tasks:
        r = _load(out, t)
        if r is None:
            todo.append(t)
        else:
            rows[t.key] = r
    progress = _Progress(len(todo), quiet)

    def finish(t: SweepTask, row: dict[str, Any]) -> None:
        row.setdefault("success", int(is_success(row)))
        rows[t.key] = row
        _store(out, t, row)
        progress.step(t, row)

    execute(todo, jobs=None if jobs is None else int(jobs), scheduler=scheduler, task_fn=task_fn, finish=finish)
    progress.close()
    sweep = sweep_table(rows[t.key] for t in tasks)
    rob = robustness_table(sweep)
    write_atomic(out / "sweep.csv", sweep.to_csv(index=False))
    write_atomic(out / "robustness.csv", rob.to_csv(index=False))
    from .bench import cpu_model
    from .robustness_report import reading

    if command is None:
        command = (f"forceqp sweep {scenario if isinstance(scenario, str) else sc.name} "
                   f"--samples {samples} --solvers {' '.join(solvers)}"
                   + (f" --duration {duration:g}" if duration is not None else "")
                   + f" --seed {seed} --profile {profile} --out {out}")
    wall = time.monotonic() - t_start if todo else None
    write_atomic(out / "READING.md", reading(
        sweep, rob, command=command, scenario=sc.name, duration=sc.duration,
        force_max=FORCE_RMSE_MAX_N, pos_max=POS_RMSE_MAX_M, limit_tol=LIMIT_TOL, wall_s=wall,
        machine=f"{cpu_model()}, {os.cpu_count()} cores" + (f", {jobs} jobs" if jobs else "")))
    return SweepResult(sweep, rob, ran=len(todo), reused=len(tasks) - len(todo))


def _prepare_out(out: Path) -> None:
    """Check (creating nothing) that ``out`` can be written, then create ``out/tasks``."""
    from .io import check_writable_target, ensure_dir

    check_writable_target(out)
    ensure_dir(out / "tasks")


# --------------------------------------------------------------------------------------
# CLI


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``forceqp sweep`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "sweep", help="Monte Carlo sweep over the unknowns (stiffness, damping, lengths, θ0, noise)",
        description="Draw N samples of the unknowns, run each with every listed backend, write "
                    "DIR/sweep.csv and DIR/robustness.csv (resumable: finished tasks in DIR/tasks/).")
    p.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or path to a TOML file")
    p.add_argument("--samples", type=int, required=True, metavar="N", help="number of samples")
    p.add_argument("--solvers", nargs="+", required=True, metavar="NAME", help="backends to run")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="override the duration (s)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="master seed (default 0)")
    p.add_argument("--profile", default="default", metavar="P", help="settings profile (default|high)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", type=int, default=None, metavar="N", help="local worker processes (default: all cores)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--accuracy", action="store_true",
                   help="also check every step against the reference (sol_err_*, obj_gap_*; ~2x cost)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd)
    return p


def cmd(args: argparse.Namespace) -> int:
    """``forceqp sweep``: returns the exit status (2 on a user error, printed as one line)."""
    try:
        t0 = time.monotonic()
        res = run_sweep(args.scenario, args.samples, args.solvers, args.out,
                        duration=args.duration, seed=args.seed, jobs=args.jobs,
                        scheduler=args.scheduler, profile=args.profile, quiet=args.quiet,
                        accuracy=args.accuracy,
                        command="forceqp " + " ".join(shlex.quote(a) for a in sys.argv[1:])
                        if Path(sys.argv[0]).name == "forceqp" else None)
    except ForceQPError as exc:
        print(f"forceqp: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(f"sweep: {res.ran} tasks run, {res.reused} reused, {time.monotonic() - t0:.1f} s; "
              f"wrote {Path(args.out) / 'sweep.csv'} and {Path(args.out) / 'robustness.csv'}",
              file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry (``python -m forceqp.sweep ...``), same as ``forceqp sweep ...``."""
    parser = argparse.ArgumentParser(prog="forceqp")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(["sweep", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
