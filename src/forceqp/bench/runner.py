"""The one runner under ``forceqp bench``, ``forceqp sweep`` and ``forceqp export``.

A *plan* (bench: scenarios × backends × profiles; sweep: samples × backends) is a list of
:class:`Task`. The runner

- fingerprints each task (:func:`fingerprint`: a digest of everything its result depends on),
- keeps one record per finished task in a :class:`Store` (a JSON file per task, written
  atomically: temporary file, then rename), so a rerun with the same arguments runs only the
  tasks whose record is missing, unreadable or has another fingerprint (resume),
- runs the rest on one executor (:func:`execute`): in this process for ``jobs = 1``, on
  ``jobs`` local worker processes (spawned, one BLAS/OpenMP thread each), or on a Dask
  ``distributed`` cluster (``scheduler="tcp://host:port"``, through
  ``Client.get_executor()``; ``distributed`` is the optional extra ``forceqp[dask]``, imported
  only then — without it :class:`~forceqp.errors.MissingExtraError` names the extra),
- and shows one progress display (:class:`Progress`, on stderr; ``quiet`` silences it).

Task functions are plain top-level functions ``fn(spec) -> result`` (picklable, no file
access needed on the worker: results travel back to this process, which writes them). While a
task runs it may call :func:`report_steps` with the control steps it has done; the display
counts them (in this process and on local workers; on Dask a task counts when it finishes).

A task that raises, or kills its worker process, is reported to ``on_error`` with a one-line
message and the others go on: after a local pool breaks, the tasks that were in flight are
rerun one at a time in fresh one-worker pools, so only the task that kills its worker again
is lost.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import math
import os
import queue as _queue
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, TextIO


from . import io as fio
from ..errors import MissingExtraError, OutputError
from ..version import __version__


# --------------------------------------------------------------------------------------
# tasks and fingerprints


@dataclass(frozen=True)
class Task:
    """One independent unit of a plan.

    Attributes:
        key: unique within the plan (stored in the record; names the task in messages).
        record: path of the task's record relative to the store's root.
        fingerprint: :func:`fingerprint` of everything the result depends on.
        spec: the picklable input of the task function.
        weight: progress weight (control steps).
        label: what the progress display shows.
        artifacts: files (relative to the store's root) that must exist for the task to be done.
    """

    key: str
    record: str
    fingerprint: str
    spec: Any
    weight: int = 1
    label: str = ""
    artifacts: tuple[str, ...] = ()


def plain(value: Any) -> Any:
    """``value`` as JSON-able plain data with sorted keys (:func:`forceqp.bench.io.jsonable`):
    what a fingerprint is taken of."""
    return fio.jsonable(value, sort_keys=True)


def fingerprint(*parts: Any) -> str:
    """A 16-hex digest of ``parts`` (as :func:`plain` JSON) and the forceqp version."""

    blob = json.dumps({"parts": plain(list(parts)), "forceqp": __version__}, sort_keys=True)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:16]


def safe_name(name: str) -> str:
    """``name`` usable as one path component (anything but ``[A-Za-z0-9-_.@+]`` becomes ``_``)."""
    return "".join(c if (c.isalnum() or c in "-_.@+") else "_" for c in name)


# --------------------------------------------------------------------------------------
# the store


class Store:
    """Task records under ``root``: ``root/<task.record>`` = ``{"key", "fingerprint", ...}``.

    A task is *done* when its record reads as JSON with the task's key and fingerprint and
    every artifact exists. Records are written atomically (:func:`forceqp.bench.io.write_json`).
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    def path(self, task: Task) -> Path:
        return self.root / task.record

    def load(self, task: Task) -> dict[str, Any] | None:
        """The task's record, or None when it is not done (missing, corrupt, stale)."""
        try:
            doc = fio.read_json(self.path(task))
        except (OSError, ValueError):
            return None
        if not isinstance(doc, dict) or doc.get("key") != task.key or doc.get("fingerprint") != task.fingerprint:
            return None
        if not all((self.root / a).is_file() for a in task.artifacts):
            return None
        return doc

    def save(self, task: Task, result: Mapping[str, Any]) -> None:
        """Write the task's record: its key, fingerprint and ``result``'s items (strict JSON,
        :func:`forceqp.bench.io.write_json`; non-finite numbers read back as numbers)."""
        p = self.path(task)
        fio.ensure_dir(p.parent)
        fio.write_json(p, {"key": task.key, "fingerprint": task.fingerprint, **dict(result)})

    def pending(self, tasks: Sequence[Task], rerun: bool = False) -> list[Task]:
        """The tasks that are not done (all of them with ``rerun``)."""
        return list(tasks) if rerun else [t for t in tasks if self.load(t) is None]


# --------------------------------------------------------------------------------------
# progress


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = int(round(s))
    return f"{s // 60:02d}:{s % 60:02d}" if s < 3600 else f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """One display on ``stream``: share of the work done (by task weight), tasks done, the
    current task, elapsed and estimated remaining time. On a terminal one bar redrawn in place
    (at most 5 Hz); otherwise one line per finished task (at most about 50 lines in all).
    ``quiet`` silences it."""

    def __init__(self, tasks: Sequence[Task], stream: TextIO | None = None, quiet: bool = False) -> None:
        self.weights = {t.key: max(1, int(t.weight)) for t in tasks}
        self.total = max(1, sum(self.weights.values()))
        self.ntasks = len(tasks)
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.done: dict[str, int] = {}
        self.finished = 0
        self.current = ""
        self.every = max(1, self.ntasks // 50)
        self._last = 0.0

    def update(self, task: Task, steps: int | None = None) -> None:
        """``task`` is running and has done ``steps`` of its weight."""
        if steps is not None:
            self.done[task.key] = min(int(steps), self.weights.get(task.key, 1))
        self.current = task.label or task.key
        self._draw()

    def finish(self, task: Task, failed: bool = False) -> None:
        """``task`` ended (``failed``: with an error)."""
        self.done[task.key] = self.weights.get(task.key, 1)
        self.finished += 1
        self.current = task.label or task.key
        if not self.tty and not self.quiet and (self.finished % self.every == 0 or self.finished == self.ntasks):
            el = time.perf_counter() - self.t0
            tag = "FAILED" if failed else "done"
            print(f"[{self.finished}/{self.ntasks}] {self.current} {tag} ({self._pct():.0f}%, "
                  f"{_fmt_s(el)} elapsed, ~{_fmt_s(self._remaining())} left)", file=self.stream, flush=True)
        self._draw(force=True)

    def _pct(self) -> float:
        return 100.0 * min(1.0, sum(self.done.values()) / self.total)

    def _remaining(self) -> float:
        done = sum(self.done.values())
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
        line = (f"\r[{'#' * fill}{'.' * (width - fill)}] {pct:3.0f}% {self.finished}/{self.ntasks} "
                f"| {self.current[:40]:<40} | {_fmt_s(now - self.t0)} elapsed, ~{_fmt_s(self._remaining())} left")
        self.stream.write(line)
        self.stream.flush()

    def close(self) -> None:
        if self.tty and not self.quiet and self.ntasks:
            self.stream.write("\n")
            self.stream.flush()


# the channel from a running task to the display -------------------------------------------
_REPORT: Callable[[str, int], None] | None = None
_CURRENT: str | None = None


def report_steps(done: int) -> None:
    """Called by a running task: it has done ``done`` control steps (best effort, cheap)."""
    if _REPORT is not None and _CURRENT is not None:
        try:
            _REPORT(_CURRENT, int(done))
        except Exception:  # progress never breaks a task
            pass


def _worker_init(q: Any) -> None:
    global _REPORT
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    _REPORT = lambda key, done: q.put_nowait((key, done))  # noqa: E731


def _call(fn: Callable[[Any], Any], key: str, spec: Any) -> Any:
    """Run ``fn(spec)`` with ``key`` as the task that :func:`report_steps` reports for."""
    global _CURRENT
    _CURRENT = key
    try:
        return fn(spec)
    finally:
        _CURRENT = None


def _message(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


# --------------------------------------------------------------------------------------
# execution


def _run_in_pool(make_executor: Callable[[], cf.Executor], tasks: list[Task], limit: int,
                 fn: Callable[[Any], Any], on_result: Callable[[Task, Any], None],
                 on_error: Callable[[Task, str], None], poll: Callable[[], None]
                 ) -> tuple[list[Task], list[Task]]:
    """Run ``tasks`` on a fresh executor with at most ``limit`` in flight.

    Returns ``(suspects, unstarted)``: empty when everything ended; after a process pool broke,
    the tasks in flight then (one of them killed its worker) and those not submitted yet.
    """
    todo = list(reversed(tasks))
    inflight: dict[cf.Future, Task] = {}
    broken: list[Task] = []

    def settle(fut: cf.Future, t: Task) -> None:
        try:
            res = fut.result()
        except BrokenProcessPool:
            broken.append(t)
        except Exception as exc:  # raised on the worker, or lost with it (Dask)
            on_error(t, _message(exc))
        else:
            on_result(t, res)

    ex = make_executor()
    try:
        while todo or inflight:
            while todo and len(inflight) < limit:
                t = todo.pop()
                try:
                    inflight[ex.submit(_call, fn, t.key, t.spec)] = t
                except BrokenProcessPool:  # the pool is gone; in-flight futures fail with it
                    todo.append(t)
                    if not inflight:
                        broken.append(todo.pop())
                    break
            if not inflight:
                break
            done, _ = cf.wait(list(inflight), timeout=0.2, return_when=cf.FIRST_COMPLETED)
            poll()
            for fut in done:
                settle(fut, inflight.pop(fut))
            if broken:
                for fut, t in inflight.items():
                    settle(fut, t)
                inflight.clear()
                break
    finally:
        try:
            ex.shutdown(wait=True, cancel_futures=True)
        except TypeError:  # distributed's ClientExecutor.shutdown(wait) has no cancel_futures
            ex.shutdown(wait=True)
        poll()
    unstarted = [t for t in reversed(todo) if t not in broken]
    return broken, unstarted


def _connect(scheduler: str) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise MissingExtraError("--scheduler (a Dask cluster)", "distributed", "dask") from None
    try:
        return Client(scheduler, timeout="30s")
    except Exception as exc:
        raise OutputError(f"cannot connect to the Dask scheduler at {scheduler}: {_message(exc)}") from None


def check_scheduler(scheduler: str | None) -> None:
    """Raise :class:`OutputError` now (before a plan writes anything) if ``scheduler`` is given
    and cannot be reached, :class:`MissingExtraError` if ``distributed`` is not installed."""
    if scheduler:
        _connect(scheduler).close()


def execute(tasks: Sequence[Task], fn: Callable[[Any], Any], *, on_result: Callable[[Task, Any], None],
            on_error: Callable[[Task, str], None], jobs: int | None = 1, scheduler: str | None = None,
            progress: Progress | None = None) -> None:
    """Run every task's ``fn(task.spec)`` on the chosen executor (module docstring).

    ``on_result(task, result)`` and ``on_error(task, message)`` are called in this process as
    tasks end, in the order they end. ``jobs``: local processes (None: every core; 1: in this
    process); with ``scheduler`` the at most ``jobs`` (default twice the cluster's threads)
    tasks in flight go to that Dask scheduler.

    Raises:
        OutputError: the Dask scheduler cannot be reached.
        MissingExtraError: ``scheduler`` is given and ``distributed`` (``forceqp[dask]``) is
            not installed.
    """
    global _REPORT
    tasks = list(tasks)
    if not tasks:
        return
    by_key = {t.key: t for t in tasks}

    def on_steps(key: str, done: int) -> None:
        if progress is not None and key in by_key:
            progress.update(by_key[key], done)

    def ok(t: Task, res: Any) -> None:
        on_result(t, res)
        if progress is not None:
            progress.finish(t)

    def bad(t: Task, msg: str) -> None:
        on_error(t, msg)
        if progress is not None:
            progress.finish(t, failed=True)

    if scheduler:
        client = _connect(scheduler)
        try:
            threads = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
            limit = jobs or max(2, 2 * threads)
            lost, unstarted = _run_in_pool(lambda: client.get_executor(pure=False), tasks, limit, fn,
                                           ok, bad, lambda: None)
            for t in lost + unstarted:  # a Dask executor does not break like a process pool
                bad(t, "task lost by the Dask executor")
        finally:
            client.close()
        return

    jobs = jobs or os.cpu_count() or 1
    if jobs == 1:
        _REPORT = on_steps
        try:
            for t in tasks:
                if progress is not None:
                    progress.update(t, 0)
                try:
                    res = _call(fn, t.key, t.spec)
                except Exception as exc:  # one failed task must not lose the others
                    bad(t, _message(exc))
                else:
                    ok(t, res)
        finally:
            _REPORT = None
        return

    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    q = ctx.Queue()

    def poll() -> None:
        while True:
            try:
                key, done = q.get_nowait()
            except (_queue.Empty, OSError, EOFError, ValueError):
                return
            on_steps(key, done)

    def pool(n: int) -> Callable[[], cf.Executor]:
        return lambda: cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init,
                                              initargs=(q,))

    pending = tasks
    try:
        while pending:
            suspects, pending = _run_in_pool(pool(min(jobs, len(pending))), pending, jobs, fn, ok, bad, poll)
            for t in suspects:  # isolate the task that killed its worker: rerun each one alone
                again, _ = _run_in_pool(pool(1), [t], 1, fn, ok, bad, poll)
                if again:
                    bad(t, "BrokenProcessPool: the worker process died while running this task "
                           "(killed or crashed)")
    finally:
        q.close()


#: The record file of a bench cell (``DIR/<scenario>/<label>/cell.json``).
CELL_RECORD = "cell.json"


def load_cells(folder: str | os.PathLike) -> dict[tuple[str, str], dict[str, Any]]:
    """(scenario, label) → cell.json of every finished cell under ``folder``."""
    cells = {}
    for p in sorted(Path(folder).glob(f"*/*/{CELL_RECORD}")):
        if not (p.parent / "summary.csv").is_file():
            continue
        try:
            meta = fio.read_json(p)
            cells[(meta["scenario_info"]["name"], meta.get("label", p.parent.name))] = meta
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return cells
