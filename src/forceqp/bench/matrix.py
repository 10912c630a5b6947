"""The benchmark plan: scenarios × backends × profiles, one independent *cell* each.

A cell runs one closed loop (:class:`forceqp.loop.Simulation`) with an
:class:`~forceqp.bench.accuracy.AccuracyObserver` (accuracy against ``reference`` on every step,
outside the timed step). Cells are :class:`forceqp.bench.runner.Task` s: they run through
:func:`forceqp.bench.runner.execute` (in this process for ``jobs = 1``, on local processes, or on a
Dask cluster with ``scheduler``), longest first, with one progress display. The worker only
simulates (:func:`simulate_cell`); this process writes each cell's folder
``DIR/<scenario>/<solver>/`` (``<solver>@<profile>`` for a profile other than ``default``,
``…+<law>`` for an adaptation law other than the scenario's own, ``--laws``, ``…~<objective>``
for an objective other than the scenario's own, ``--objectives``; characters other
than ``[A-Za-z0-9-_.@+]`` become ``_``), in this order, each file atomically:

    trace.csv     the trace, exactly :func:`forceqp.loop.recorder.columns` (n, n_params) of the arm
    derived.csv   per step: t, pos_err_t_m (tangential error), sol_err, obj_gap, ya_err2
                  (‖Yâ − ẋ‖², :func:`forceqp.bench.metrics.regressor_error`), omega_sq (‖ω‖²)
    cell.json     the cell's record in the :class:`~forceqp.bench.runner.Store`: key, fingerprint,
                  what was run, scenario facts, backend settings, wall time, and the
                  statistics the claims read (limit excursions, settle times per segment,
                  estimate drift)
    summary.csv   the cell's one summary row (:data:`forceqp.bench.metrics.SUMMARY_COLUMNS`)

A cell is *done* when its cell.json has the cell's fingerprint and its trace.csv and
summary.csv exist (summary.csv, written last, is deleted before a cell is rewritten). A rerun
with the same arguments runs only the cells not done (``rerun=True`` forces all);
``DIR/summary.csv`` is assembled from the cells' rows in matrix order, with ``DIR/meta.json``,
the figures (:mod:`forceqp.bench.figures`) and ``DIR/README.md`` (:mod:`forceqp.bench.report`).
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence, TextIO

import numpy as np

from . import io as fio
from . import metrics, runner
from ..errors import ForceQPError
from .provenance import META_KEYS, build_meta, now_iso, throughput
from ..scenario import load_scenario
from .accuracy import AccuracyObserver
from ..loop import Simulation
from ..scenario.build import robot_model
from .. import adaptation, solvers
from ..control.objectives import get as get_objective
from ..errors import SettingError
from ..scenario import shipped_scenarios
from . import figures as plots
from . import report

__all__ = ["Cell", "BenchResult", "DEFAULT_SOLVERS", "META_KEYS", "plan", "run_bench", "run_cell",
           "simulate_cell", "write_cell"]

#: The default backends (the default scenarios are every shipped one: the chapter's five, the robot
#: scenarios and the physics-plant scenarios, listed at run time).
DEFAULT_SOLVERS: tuple[str, ...] = ("rnn", "osqp", "proxqp", "clarabel", "pjmi", "reference")
#: The contact scenarios (issue 21), left out of the default matrix (its 3-minute budget) and run
#: with ``forceqp bench --scenarios`` these (README, "Contact").
CONTACT_SCENARIOS: tuple[str, ...] = ("sphere-polish", "cylinder-circle-mujoco",
                                      "circle-mujoco-guarded", "panda-circle-mujoco-guarded")
DERIVED_COLUMNS = ("t", "pos_err_t_m", "sol_err", "obj_gap", "ya_err2", "omega_sq")
RECORD = runner.CELL_RECORD
ARTIFACTS = ("trace.csv", "summary.csv")


@dataclass(frozen=True)
class Cell:
    """One run of the matrix. ``scenario`` is a shipped name or a TOML path; ``law`` an
    adaptation law replacing the scenario's own (None: the scenario's ``[controller]
    adaptation``; :func:`plan` stores None when the law asked for is the scenario's own)."""

    scenario: str
    solver: str
    profile: str = "default"
    duration: float | None = None
    dt: float | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    relaxed: bool = False
    law: str | None = None
    objective: str | None = None

    @property
    def label(self) -> str:
        """Backend label in tables and legends: the solver, plus ``@profile`` if not default,
        plus ``+law`` when the cell runs another adaptation law than its scenario's own, plus
        ``~objective`` when it runs another objective than its scenario's own."""
        base = self.solver if self.profile == "default" else f"{self.solver}@{self.profile}"
        base = base if self.law is None else f"{base}+{self.law}"
        return base if self.objective is None else f"{base}~{self.objective}"

    def load(self) -> Any:
        """The effective scenario: overrides, law and objective applied."""

        return load_scenario(self.scenario).with_overrides(
            duration=self.duration, dt=self.dt).with_law(self.law).with_objective(self.objective)

    def folder(self, scenario_name: str) -> str:
        return f"{runner.safe_name(scenario_name)}/{runner.safe_name(self.label)}"


def cell_fingerprint(cell: Cell, scenario: Any) -> str:
    """What a cell's result depends on: every field of the effective scenario (its file path
    aside), backend, profile, settings, relaxed."""
    sc = runner.plain(scenario)
    sc.pop("source", None)
    return runner.fingerprint(sc, cell.solver, cell.profile,
                              {str(k): str(v) for k, v in dict(cell.settings).items()}, bool(cell.relaxed))


def cell_task(cell: Cell, scenario: Any, folder: str = "") -> runner.Task:
    """The runner's task of a cell whose folder is ``folder`` under the store's root."""
    prefix = f"{folder}/" if folder else ""
    return runner.Task(key=f"{scenario.name}/{cell.label}", record=prefix + RECORD,
                       fingerprint=cell_fingerprint(cell, scenario), spec=cell, weight=scenario.steps,
                       label=f"{scenario.name}/{cell.label}", artifacts=tuple(prefix + a for a in ARTIFACTS))


# --------------------------------------------------------------------------------------
# one cell


def _claim_stats(trace: Any, info: Mapping[str, Any], e_t: np.ndarray) -> dict[str, Any]:
    """Statistics the README's claims read (no trace needed afterwards)."""
    t = np.asarray(trace["t"], float)
    out: dict[str, Any] = {}
    out["angle_excursions"] = metrics.limit_excursions(trace, info["theta_min"], info["theta_max"], "theta_")
    out["velocity_excursions"] = metrics.limit_excursions(trace, info["dtheta_min"], info["dtheta_max"], "dtheta_")
    starts = info["segment_starts"]
    seg = []
    for i, s in enumerate(starts):
        end = starts[i + 1] if i + 1 < len(starts) else math.inf
        m = (t >= s - 1e-12) & (t < end - 1e-12)
        seg.append(metrics.settle_time(t[m], e_t[m], [s]) if m.any() else math.nan)
    out["segment_settle_s"] = seg
    out["pos_settle_1mm_s"] = metrics.settle_time(t, e_t, starts, band=0.001)
    ori = np.asarray(trace["ori_err_rad"], float)
    out["ori_settle_0.01rad_s"] = metrics.settle_time(t, ori, starts, band=0.01)
    ferr = np.abs(np.asarray(trace["force_true_n"], float) - np.asarray(trace["force_d_n"], float))
    out["force_settle_1N_s"] = metrics.settle_time(t, ferr, [0.0], band=1.0)
    out["force_within_1N_after_contact_s"] = force_settle_after_contact(trace)
    # estimate drift over the last 20 % of the run
    drift = {}
    if t.size:
        k0 = int(0.8 * t.size)
        for c in ("kp_hat", "kd_hat", *metrics.joint_columns(trace, "a_hat_")):
            v = np.asarray(trace[c], float)
            tail = v[k0:]
            drift[c] = {"initial": float(v[0]), "final": float(v[-1]),
                        "tail_range": float(np.nanmax(tail) - np.nanmin(tail)) if tail.size else math.nan,
                        "tail_from_t": float(t[k0])}
    out["estimates"] = drift
    qn = np.linalg.norm(np.column_stack([np.asarray(trace[c], float)
                                         for c in metrics.joint_columns(trace, "dtheta_")]), axis=1)
    out["peak_qdot_t"] = float(t[int(np.nanargmax(qn))]) if t.size and np.isfinite(qn).any() else math.nan
    out["diverged"] = bool(getattr(trace, "attrs", {}).get("diverged", False))
    return out


def force_settle_after_contact(trace: Any, band: float = 1.0) -> float:
    """Time (s) from the first contact (first step with F_true > 0) until |F_true − F_d| stays
    below ``band`` (N) to the end of the run: 0 if it never leaves the band after contact,
    NaN without contact or when the last step is outside the band
    (:func:`forceqp.bench.metrics.settle_time` on the steps from the first contact)."""
    t = np.asarray(trace["t"], float)
    f = np.asarray(trace["force_true_n"], float)
    touch = np.nonzero(f > 0.0)[0]
    if not touch.size:
        return math.nan
    k = int(touch[0])
    ferr = np.abs(f - np.asarray(trace["force_d_n"], float))
    return metrics.settle_time(t[k:], ferr[k:], [float(t[k])], band=band)


def simulate_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell (the task function: no file access) and return what its folder holds:
    ``trace`` (DataFrame), ``derived`` (columns), ``row`` (summary row) and ``meta``."""

    t_start = time.perf_counter()
    sc = cell.load()
    sim = Simulation(sc, cell.solver, profile=cell.profile, settings=dict(cell.settings),
                     relaxed=cell.relaxed)
    acc = AccuracyObserver(sc.steps)
    trace = sim.run(observer=acc, progress=lambda done, total: runner.report_steps(done))
    info = metrics.scenario_info(sc)
    n = len(trace)
    e_t = metrics.tangential_error(trace, info["normal"])
    omega = trace[metrics.joint_columns(trace, "dtheta_")].to_numpy()
    derived = {
        "t": trace["t"].to_numpy(),
        "pos_err_t_m": e_t,
        "sol_err": acc.sol_err[:n],
        "obj_gap": acc.obj_gap[:n],
        "ya_err2": metrics.regressor_error(trace, info["lengths"], robot_model(sc)),
        "omega_sq": np.einsum("ij,ij->i", omega, omega),
    }
    row = metrics.summarize(trace, info, solver=cell.solver, profile=cell.profile,
                            accuracy={"sol_err": derived["sol_err"], "obj_gap": derived["obj_gap"]},
                            dynamics=metrics.dynamics_series(trace, sc))
    meta = {
        "label": cell.label,
        "solver": cell.solver,
        "profile": cell.profile,
        "law": cell.law,
        "objective": cell.objective,
        "is_qp_solver": bool(sim.backend.is_qp_solver),
        "scenario_info": info,
        "settings": dict(trace.attrs.get("settings", {})),
        "relaxed": bool(cell.relaxed),
        "diverged": bool(trace.attrs.get("diverged", False)),
        "setup_us": float(trace.attrs.get("setup_us", math.nan)),
        "wall_s": time.perf_counter() - t_start,
        "steps": int(len(trace)),
        "loop_s": float(np.nansum(trace["period_us"].to_numpy(float)) * 1e-6),
        "stats": _claim_stats(trace, info, e_t),
    }
    return {"trace": trace, "derived": derived, "row": row, "meta": meta}


def write_cell(store: runner.Store, task: runner.Task, result: Mapping[str, Any]) -> None:
    """Write a simulated cell into its folder (module docstring's order, each atomically)."""
    d = fio.ensure_dir(store.path(task).parent)
    summary_path = d / "summary.csv"
    if summary_path.exists():
        summary_path.unlink()
    fio.remove_stale_temp(d)
    fio.write_csv(d / "trace.csv", result["trace"])
    fio.write_csv(d / "derived.csv", result["derived"], DERIVED_COLUMNS)
    store.save(task, result["meta"])
    fio.write_csv(summary_path, metrics.summary_frame([result["row"]]), float_format="%r")


def run_cell(cell: Cell, out_dir: str | os.PathLike) -> dict[str, Any]:
    """Run one cell in this process and write its files into ``out_dir``; return its row."""
    sc = cell.load()
    result = simulate_cell(cell)  # bad solver, profile or settings raise here, before any write
    store = runner.Store(fio.ensure_dir(out_dir))
    write_cell(store, cell_task(cell, sc), result)
    return result["row"]


# --------------------------------------------------------------------------------------
# the matrix


@dataclass
class BenchResult:
    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    failed: list[tuple[str, str]]
    wall_s: float
    out: Path
    #: closed-loop steps per second per worker over the cells (meta.json ``throughput``)
    steps_per_s: float = math.nan


def plan(scenarios: Sequence[str], solver_names: Sequence[str], profiles: Sequence[str],
         duration: float | None = None, dt: float | None = None,
         settings: Mapping[str, Any] | None = None,
         laws: Sequence[str] | None = None,
         objective_names: Sequence[str] | None = None) -> list[tuple[Cell, Any]]:
    """Validate everything the matrix needs and return its (cell, scenario) pairs.

    Loads every scenario and builds every backend once (unknown names, profiles, settings or
    laws raise their :class:`~forceqp.errors.ForceQPError` here, before anything is written).
    ``laws``: the adaptation-law axis (None: each scenario's own law); the order of the matrix
    is scenario × backend × profile × law × objective. ``objective_names``: the objective axis
    (None: each scenario's own; :mod:`forceqp.control.objectives`).
    """

    law_list: list[str | None] = [None]
    if laws:
        law_list = list(dict.fromkeys(laws))
        for law in law_list:
            try:
                adaptation.get(law)
            except ValueError as exc:
                raise SettingError(f"--laws: {exc}") from None

    obj_list: list[str | None] = [None]
    if objective_names:
        obj_list = list(dict.fromkeys(objective_names))
        for name in obj_list:
            try:
                get_objective(name)
            except ValueError as exc:
                raise SettingError(f"--objectives: {exc}") from None

    loaded = []
    for s in scenarios:
        sc = load_scenario(s).with_overrides(duration=duration, dt=dt)
        loaded.append((s, sc))
    names = [sc.name for _, sc in loaded]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ForceQPError(f"scenario name(s) given twice: {', '.join(sorted(dup))}")
    for name in solver_names:
        for p in profiles:
            try:
                solvers.make(name, profile=p, **dict(settings or {}))
            except ImportError as exc:
                raise ForceQPError(f"solver '{name}' cannot be loaded: {exc}") from None
    cells = []
    for s, sc in loaded:
        for name in solver_names:
            for p in profiles:
                for law in law_list:
                    own = law is None or law == sc.controller.adaptation
                    for obj in obj_list:
                        own_obj = obj is None or obj == sc.controller.objective
                        cell = Cell(s, name, p, duration, dt, dict(settings or {}),
                                    law=None if own else law, objective=None if own_obj else obj)
                        eff = sc if own else sc.with_law(law)
                        cells.append((cell, eff if own_obj else eff.with_objective(obj)))
    return cells


def run_bench(scenarios: Sequence[str] | None = None, solver_names: Sequence[str] | None = None,
              profiles: Sequence[str] = ("default",), duration: float | None = None,
              out: str | os.PathLike = "results", jobs: int | None = None, rerun: bool = False,
              quiet: bool = False, figures: bool = True, command: str | None = None,
              stream: TextIO | None = None, scheduler: str | None = None,
              laws: Sequence[str] | None = None,
              objective_names: Sequence[str] | None = None) -> BenchResult:
    """Run the matrix (see module docstring); return the rows and what ran.

    ``laws``: adaptation laws to run every (scenario, backend, profile) with (None: each
    scenario's own; :mod:`forceqp.adaptation`). ``objective_names``: objectives likewise (None:
    each scenario's own; :mod:`forceqp.control.objectives`).

    ``jobs``: local worker processes (default 1: in this process); ``scheduler``: address of a
    Dask scheduler (``tcp://host:port``) to run the cells on instead (``jobs`` then caps the
    cells in flight; default twice the cluster's threads).

    Raises :class:`~forceqp.errors.ForceQPError` for bad arguments before writing anything.
    A cell that raises is reported in ``failed`` (its folder has no summary.csv) and the
    others go on; DIR/summary.csv then holds the finished cells.
    """

    t0 = time.perf_counter()
    started = now_iso()
    scenarios = list(scenarios) if scenarios else [s for s in shipped_scenarios()
                                                   if s not in CONTACT_SCENARIOS]
    solver_names = list(solver_names) if solver_names else list(DEFAULT_SOLVERS)
    profiles = list(dict.fromkeys(profiles or ("default",)))
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1):
        raise ForceQPError(f"--jobs must be >= 1, got {jobs}")
    if jobs is None and not scheduler:
        jobs = 1
    cells = plan(scenarios, solver_names, profiles, duration, laws=laws,
                 objective_names=objective_names)
    fio.check_writable_target(out)
    runner.check_scheduler(scheduler)
    out = fio.ensure_dir(out)
    fio.remove_stale_temp(out)
    stream = stream if stream is not None else sys.stderr
    store = runner.Store(out)

    tasks = [cell_task(cell, sc, cell.folder(sc.name)) for cell, sc in cells]
    todo = sorted(store.pending(tasks, rerun), key=lambda t: -t.weight)
    failed: list[tuple[str, str]] = []
    if not quiet and len(todo) < len(tasks):
        print(f"{len(tasks) - len(todo)} of {len(tasks)} cells already done in {out} (use --rerun to redo them)",
              file=stream, flush=True)
    progress = runner.Progress(todo, stream=stream, quiet=quiet)
    runner.execute(todo, simulate_cell, jobs=jobs, scheduler=scheduler, progress=progress,
                   on_result=lambda t, res: write_cell(store, t, res),
                   on_error=lambda t, msg: failed.append((t.label, msg)))
    progress.close()

    rows = []
    settings: dict[str, Any] = {}
    loops = []
    for (cell, _), task in zip(cells, tasks):
        doc = store.load(task)
        if doc is None:
            continue
        rows.append(metrics.read_summary(store.root / task.artifacts[1]).iloc[0].to_dict())
        settings[cell.label] = doc.get("settings", {})
        loops.append((str(doc.get("scenario_info", {}).get("plant", "kinematic")), cell.solver,
                      int(doc.get("steps", 0)), float(doc.get("loop_s", math.nan))))
    frame = metrics.summary_frame(rows)
    fio.write_csv(out / "summary.csv", frame, float_format="%r")
    cmd = command if command is not None else "forceqp bench"
    rate = throughput(loops)
    fio.write_json(out / "meta.json", build_meta(cmd, started, settings, rate))
    result = BenchResult(rows=rows, ran=len(todo), skipped=len(tasks) - len(todo), failed=failed,
                         wall_s=time.perf_counter() - t0, out=out,
                         steps_per_s=math.nan if rate is None else rate["all"])
    if figures and rows:

        plots.plot_dir(out, jobs=jobs or 1)

    report.write_readme(out, wall_s=time.perf_counter() - t0, ran=result.ran, skipped=result.skipped,
                        jobs=jobs, failed=failed, scheduler=scheduler)
    result.wall_s = time.perf_counter() - t0
    return result
