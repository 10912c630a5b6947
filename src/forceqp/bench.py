"""The benchmark matrix: scenarios × backends × profiles, one independent *cell* each.

A cell runs one closed loop (:class:`forceqp.loop.Simulation`) with an
:class:`~forceqp.accuracy.AccuracyObserver` (accuracy against ``reference`` on every step,
outside the timed step) and writes, into its own folder ``DIR/<scenario>/<solver>/``
(``<solver>@<profile>`` for a profile other than ``default``; ``:`` in a solver name becomes
``_``), in this order, each file atomically:

    trace.csv     the trace, exactly :data:`forceqp.trace.COLUMNS`
    derived.csv   per step: t, pos_err_t_m (tangential error), sol_err, obj_gap, ya_err2
                  (‖Yâ − ẋ‖², :func:`forceqp.metrics.regressor_error`), omega_sq (‖ω‖²)
    cell.json     the cell's key (what was run), scenario facts, backend settings, wall time,
                  and the statistics the results README needs (limit excursions, settle
                  times per segment, estimate drift)
    summary.csv   the cell's one summary row (:data:`forceqp.metrics.SUMMARY_COLUMNS`)

An existing ``summary.csv`` is deleted before a cell starts, so a cell is *done* exactly when
its summary.csv exists and its cell.json's key equals the key asked for. A rerun with the same
arguments skips done cells (``rerun=True`` forces all); ``DIR/summary.csv`` is assembled from
the cells' rows at the end (atomically), with ``DIR/meta.json``, the figures
(:mod:`forceqp.plots`) and ``DIR/README.md`` (:mod:`forceqp.report`).

Cells run in-process for ``jobs=1`` and in a ``concurrent.futures.ProcessPoolExecutor``
(spawned workers) otherwise, longest first; workers report progress through a queue to the one
progress bar on stderr.
"""

from __future__ import annotations

import concurrent.futures as cf
import datetime as _dt
import hashlib
import math
import os
import platform
import queue as _queue
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, TextIO

import numpy as np

from . import io as fio
from .errors import ForceQPError

#: The default matrix (the five shipped scenarios are listed at run time).
DEFAULT_SOLVERS: tuple[str, ...] = ("rnn", "osqp", "proxqp", "clarabel", "pjmi", "reference")
#: PyPI packages whose versions meta.json records (those installed).
META_PACKAGES: tuple[str, ...] = ("numpy", "pin", "qpsolvers", "osqp", "proxsuite", "clarabel", "daqp",
                                  "quadprog", "piqp", "pandas", "cvxpy")
META_KEYS: tuple[str, ...] = ("forceqp", "git_commit", "python", "packages", "cpu", "cores", "command",
                              "started", "settings")
#: Regenerating results/ (written into results/README.md).
REGENERATE_COMMAND = "forceqp bench --jobs 2 --rerun"

DERIVED_COLUMNS = ("t", "pos_err_t_m", "sol_err", "obj_gap", "ya_err2", "omega_sq")


@dataclass(frozen=True)
class Cell:
    """One run of the matrix. ``scenario`` is a shipped name or a TOML path."""

    scenario: str
    solver: str
    profile: str = "default"
    duration: float | None = None
    dt: float | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    relaxed: bool = False

    @property
    def label(self) -> str:
        """Backend label in tables and legends: the solver, plus ``@profile`` if not default."""
        return self.solver if self.profile == "default" else f"{self.solver}@{self.profile}"

    def folder(self, scenario_name: str) -> str:
        return f"{_safe(scenario_name)}/{_safe(self.label)}"


def _safe(name: str) -> str:
    return "".join(c if (c.isalnum() or c in "-_.@") else "_" for c in name)


def scenario_hash(scenario: Any) -> str:
    """A digest of every field of a Scenario (so an edited scenario file reruns its cells)."""
    return hashlib.sha256(repr(scenario).encode("utf-8")).hexdigest()[:16]


def cell_key(cell: Cell, scenario: Any) -> dict[str, Any]:
    """What identifies a cell's result: effective scenario (digest), backend, profile, knobs."""
    return fio.jsonable({
        "scenario": scenario.name, "scenario_hash": scenario_hash(scenario),
        "solver": cell.solver, "profile": cell.profile,
        "duration": float(scenario.duration), "dt": float(scenario.dt),
        "settings": {str(k): str(v) for k, v in sorted(dict(cell.settings).items())},
        "relaxed": bool(cell.relaxed),
    })


# --------------------------------------------------------------------------------------
# one cell


def _claim_stats(trace: Any, info: Mapping[str, Any], e_t: np.ndarray) -> dict[str, Any]:
    """Statistics the README's claims section reads (no trace needed afterwards)."""
    from . import metrics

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
    # estimate drift over the last 20 % of the run
    drift = {}
    if t.size:
        k0 = int(0.8 * t.size)
        for c in ("kp_hat", "kd_hat", "a_hat_1", "a_hat_2", "a_hat_3", "a_hat_4"):
            v = np.asarray(trace[c], float)
            tail = v[k0:]
            drift[c] = {"initial": float(v[0]), "final": float(v[-1]),
                        "tail_range": float(np.nanmax(tail) - np.nanmin(tail)) if tail.size else math.nan,
                        "tail_from_t": float(t[k0])}
    out["estimates"] = drift
    qn = np.linalg.norm(np.column_stack([np.asarray(trace[f"dtheta_{i}"], float) for i in range(1, 8)]), axis=1)
    out["peak_qdot_t"] = float(t[int(np.nanargmax(qn))]) if t.size and np.isfinite(qn).any() else math.nan
    out["diverged"] = bool(getattr(trace, "attrs", {}).get("diverged", False))
    return out


def run_cell(cell: Cell, out_dir: str | os.PathLike,
             progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run one cell and write its files into ``out_dir`` (created); return its summary row."""
    from . import metrics
    from .accuracy import AccuracyObserver
    from .scenario import load_scenario
    from .loop import Simulation

    t_start = time.perf_counter()
    sc = load_scenario(cell.scenario).with_overrides(duration=cell.duration, dt=cell.dt)
    sim = Simulation(sc, cell.solver, profile=cell.profile, settings=dict(cell.settings),
                     relaxed=cell.relaxed)
    d = fio.ensure_dir(out_dir)
    summary_path = d / "summary.csv"
    if summary_path.exists():
        summary_path.unlink()
    fio.remove_stale_temp(d)
    acc = AccuracyObserver(sc.steps)
    trace = sim.run(observer=acc, progress=progress)
    info = metrics.scenario_info(sc)
    n = len(trace)
    e_t = metrics.tangential_error(trace, info["normal"])
    omega = trace[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    derived = {
        "t": trace["t"].to_numpy(),
        "pos_err_t_m": e_t,
        "sol_err": acc.sol_err[:n],
        "obj_gap": acc.obj_gap[:n],
        "ya_err2": metrics.regressor_error(trace, info["lengths"]),
        "omega_sq": np.einsum("ij,ij->i", omega, omega),
    }
    row = metrics.summarize(trace, info, solver=cell.solver,
                            profile=cell.profile,
                            accuracy={"sol_err": derived["sol_err"], "obj_gap": derived["obj_gap"]})
    fio.write_csv(d / "trace.csv", trace)
    fio.write_csv(d / "derived.csv", derived, DERIVED_COLUMNS)
    meta = {
        "key": cell_key(cell, sc),
        "label": cell.label,
        "solver": cell.solver,
        "profile": cell.profile,
        "is_qp_solver": bool(sim.backend.is_qp_solver),
        "scenario_info": info,
        "settings": dict(trace.attrs.get("settings", {})),
        "relaxed": bool(cell.relaxed),
        "diverged": bool(trace.attrs.get("diverged", False)),
        "setup_us": float(trace.attrs.get("setup_us", math.nan)),
        "wall_s": time.perf_counter() - t_start,
        "stats": _claim_stats(trace, info, e_t),
    }
    fio.write_json(d / "cell.json", meta)
    fio.write_csv(d / "summary.csv", metrics.summary_frame([row]), float_format="%r")
    return row


def cell_done(cell_dir: Path, key: Mapping[str, Any]) -> bool:
    """True when ``cell_dir`` holds a finished result for ``key``."""
    try:
        if not (cell_dir / "summary.csv").is_file() or not (cell_dir / "trace.csv").is_file():
            return False
        return fio.read_json(cell_dir / "cell.json").get("key") == key
    except (OSError, ValueError):
        return False


# worker side of the process pool ----------------------------------------------------------
_QUEUE: Any = None


def _init_worker(q: Any) -> None:
    global _QUEUE
    _QUEUE = q
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _worker(cell: Cell, out_dir: str, cid: int) -> tuple[int, dict[str, Any]]:
    def progress(done: int, total: int) -> None:
        if _QUEUE is not None:
            try:
                _QUEUE.put_nowait((cid, done))
            except Exception:  # progress is best effort
                pass

    return cid, run_cell(cell, out_dir, progress)


# --------------------------------------------------------------------------------------
# progress bar


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = int(round(s))
    return f"{s // 60:02d}:{s % 60:02d}" if s < 3600 else f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class ProgressBar:
    """One bar on ``stream``: percentage of control steps done, cells done, current cell,
    elapsed and estimated remaining time. On a terminal it redraws in place (at most 5 Hz);
    otherwise it prints one line per finished cell. ``quiet`` silences it."""

    def __init__(self, total_steps: int, ncells: int, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.total = max(1, int(total_steps))
        self.ncells = ncells
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.done_steps: dict[int, int] = {}
        self.cells_done = 0
        self.current = ""
        self._last = 0.0

    def update(self, cid: int, done: int, label: str | None = None) -> None:
        self.done_steps[cid] = done
        if label:
            self.current = label
        self._draw()

    def cell_finished(self, cid: int, steps: int, label: str) -> None:
        self.done_steps[cid] = steps
        self.cells_done += 1
        self.current = label
        if not self.tty and not self.quiet:
            el = time.perf_counter() - self.t0
            print(f"[{self.cells_done}/{self.ncells}] {label} done ({self._pct():.0f}%, "
                  f"{_fmt_s(el)} elapsed, ~{_fmt_s(self._remaining())} left)", file=self.stream, flush=True)
        self._draw(force=True)

    def _pct(self) -> float:
        return 100.0 * min(1.0, sum(self.done_steps.values()) / self.total)

    def _remaining(self) -> float:
        done = sum(self.done_steps.values())
        el = time.perf_counter() - self.t0
        return el * (self.total - done) / done if done > 0 else math.inf

    def _draw(self, force: bool = False) -> None:
        if self.quiet or not self.tty:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.2:
            return
        self._last = now
        pct = self._pct()
        width = 24
        fill = int(round(width * pct / 100))
        line = (f"\r[{'#' * fill}{'.' * (width - fill)}] {pct:3.0f}% {self.cells_done}/{self.ncells} cells "
                f"| {self.current[:40]:<40} | {_fmt_s(now - self.t0)} elapsed, ~{_fmt_s(self._remaining())} left")
        self.stream.write(line)
        self.stream.flush()

    def close(self) -> None:
        if self.tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()


# --------------------------------------------------------------------------------------
# meta.json


def git_commit() -> str | None:
    """HEAD of the git checkout forceqp is imported from, or None."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() or None


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def package_versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for pkg in META_PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def build_meta(command: str, started: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """meta.json content with exactly :data:`META_KEYS`."""
    from . import __version__

    meta = {
        "forceqp": __version__,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "packages": package_versions(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "command": command,
        "started": started,
        "settings": dict(settings),
    }
    assert tuple(meta) == META_KEYS
    return meta


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")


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


def plan(scenarios: Sequence[str], solver_names: Sequence[str], profiles: Sequence[str],
         duration: float | None = None, dt: float | None = None,
         settings: Mapping[str, Any] | None = None) -> list[tuple[Cell, Any]]:
    """Validate everything the matrix needs and return its (cell, scenario) pairs.

    Loads every scenario and builds every backend once (unknown names, profiles or settings
    raise their :class:`~forceqp.errors.ForceQPError` here, before anything is written).
    """
    from . import solvers
    from .scenario import load_scenario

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
                cells.append((Cell(s, name, p, duration, dt, dict(settings or {})), sc))
    return cells


def run_bench(scenarios: Sequence[str] | None = None, solver_names: Sequence[str] | None = None,
              profiles: Sequence[str] = ("default",), duration: float | None = None,
              out: str | os.PathLike = "results", jobs: int = 1, rerun: bool = False,
              quiet: bool = False, figures: bool = True, command: str | None = None,
              stream: TextIO | None = None) -> BenchResult:
    """Run the matrix (see module docstring); return the rows and what ran.

    Raises :class:`~forceqp.errors.ForceQPError` for bad arguments before writing anything.
    A cell that raises is reported in ``failed`` (its folder has no summary.csv) and the
    others go on; DIR/summary.csv then holds the finished cells.
    """
    from . import metrics
    from .scenario import shipped_scenarios

    t0 = time.perf_counter()
    started = now_iso()
    scenarios = list(scenarios) if scenarios else list(shipped_scenarios())
    solver_names = list(solver_names) if solver_names else list(DEFAULT_SOLVERS)
    profiles = list(dict.fromkeys(profiles or ("default",)))
    if jobs < 1:
        raise ForceQPError(f"--jobs must be >= 1, got {jobs}")
    cells = plan(scenarios, solver_names, profiles, duration)
    fio.check_writable_target(out)
    out = fio.ensure_dir(out)
    fio.remove_stale_temp(out)
    stream = stream if stream is not None else sys.stderr

    todo: list[tuple[int, Cell, Any, Path]] = []
    dirs: list[Path] = []
    for cid, (cell, sc) in enumerate(cells):
        cdir = out / cell.folder(sc.name)
        dirs.append(cdir)
        if rerun or not cell_done(cdir, cell_key(cell, sc)):
            todo.append((cid, cell, sc, cdir))
    todo.sort(key=lambda item: -item[2].steps)
    total = sum(item[2].steps for item in todo)
    bar = ProgressBar(total, len(todo), stream=stream, quiet=quiet)
    labels = {cid: f"{sc.name}/{cell.label}" for cid, cell, sc, _ in todo}
    steps_of = {cid: sc.steps for cid, _, sc, _ in todo}
    failed: list[tuple[str, str]] = []
    if not quiet and len(todo) < len(cells):
        print(f"{len(cells) - len(todo)} of {len(cells)} cells already done in {out} (use --rerun to redo them)",
              file=stream, flush=True)

    if todo and jobs == 1:
        for cid, cell, sc, cdir in todo:
            bar.update(cid, 0, labels[cid])
            try:
                run_cell(cell, cdir, lambda d, n, cid=cid: bar.update(cid, d))
            except ForceQPError as exc:
                failed.append((labels[cid], str(exc)))
            except Exception as exc:  # a bug in one cell must not lose the others
                failed.append((labels[cid], f"{type(exc).__name__}: {exc}"))
            bar.cell_finished(cid, steps_of[cid], labels[cid])
    elif todo:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        with cf.ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=ctx,
                                    initializer=_init_worker, initargs=(q,)) as pool:
            futs = {pool.submit(_worker, cell, str(cdir), cid): cid for cid, cell, sc, cdir in todo}
            pending = set(futs)
            bar.update(todo[0][0], 0, labels[todo[0][0]])
            while pending:
                finished, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
                while True:
                    try:
                        cid, d = q.get_nowait()
                    except (_queue.Empty, OSError, EOFError):
                        break
                    bar.update(cid, d, labels[cid])
                for f in finished:
                    cid = futs[f]
                    exc = f.exception()
                    if exc is not None:
                        failed.append((labels[cid], f"{type(exc).__name__}: {exc}"))
                    bar.cell_finished(cid, steps_of[cid], labels[cid])
        q.close()
    bar.close()

    rows = []
    settings: dict[str, Any] = {}
    for (cell, sc), cdir in zip(cells, dirs):
        if not cell_done(cdir, cell_key(cell, sc)):
            continue
        rows.append(metrics.read_summary(cdir / "summary.csv").iloc[0].to_dict())
        try:
            settings[cell.label] = fio.read_json(cdir / "cell.json").get("settings", {})
        except (OSError, ValueError):
            pass
    frame = metrics.summary_frame(rows)
    fio.write_csv(out / "summary.csv", frame, float_format="%r")
    cmd = command if command is not None else "forceqp bench"
    fio.write_json(out / "meta.json", build_meta(cmd, started, settings))
    result = BenchResult(rows=rows, ran=len(todo), skipped=len(cells) - len(todo), failed=failed,
                         wall_s=time.perf_counter() - t0, out=out)
    if figures and rows:
        from . import plots

        plots.plot_dir(out, jobs=jobs)
    from . import report

    report.write_readme(out, wall_s=time.perf_counter() - t0, ran=result.ran, skipped=result.skipped,
                        jobs=jobs, failed=failed)
    result.wall_s = time.perf_counter() - t0
    return result
