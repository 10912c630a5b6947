"""Shared configuration of the forceqp benchmark suite (pytest-benchmark).

Run (full numbers)::

    python -m pytest benchmarks/ --benchmark-autosave

Smoke mode (CI: few rounds, short sequences and episodes, same code paths)::

    FORCEQP_BENCH_SMOKE=1 python -m pytest benchmarks/ -q --benchmark-disable
    python -m pytest benchmarks/ --smoke --benchmark-disable

Options (besides pytest-benchmark's own):

``--smoke``                 smoke mode (also ``FORCEQP_BENCH_SMOKE=1``)
``--bench-solvers NAMES``   comma/space separated backend names, or ``all`` for
                            ``forceqp.solvers.available()`` (default: :data:`DEFAULT_SOLVERS`)
``--bench-report FILE``     also write the summary tables as Markdown to FILE

The suite is outside ``testpaths`` (pyproject: ``testpaths = ["tests"]``), so a plain
``pytest`` from the repository root never runs it.

Every test registers rows with the ``record_result`` fixture; ``pytest_terminal_summary``
prints them as tables at the end of the run, with each backend's ratio to DAQP native
(measured in the same run on the same recorded problems).
"""

from __future__ import annotations

import os
import platform
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from sequences import DAQP_NATIVE, SCENARIOS, SEQUENCE_SECONDS, load_sequence


#: Backends benchmarked by default: every forceqp backend plus the fast qpsolvers paths.
#: ``--bench-solvers all`` adds the rest of ``forceqp.solvers.available()`` (qpsolvers'
#: osqp, clarabel, scs, highs, … rebuild the solver every call: over 1 ms per solve).
DEFAULT_SOLVERS: tuple[str, ...] = (
    "reference", "osqp", "proxqp", "clarabel", "rnn", "rnn-converged", "pjmi", "pjmi-clip",
    "qpsolvers:daqp", "qpsolvers:quadprog", "qpsolvers:piqp", "qpsolvers:proxqp",
)



@dataclass(frozen=True)
class BenchConfig:
    """Sizes of one benchmark run (full or smoke)."""

    smoke: bool
    solvers: tuple[str, ...]
    seq_steps: int          # steps of each recorded sequence replayed per round
    replay_rounds: int      # rounds of the solver-only replay
    step_duration: float    # s of circle for the control-step benchmark
    step_rounds: int
    episode_duration: float  # s of rhodonea for the episode benchmark
    episode_rounds: int
    report: str | None


def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("forceqp benchmarks")
    g.addoption("--smoke", action="store_true", default=False,
                help="smoke mode: few rounds, short sequences (also FORCEQP_BENCH_SMOKE=1)")
    g.addoption("--bench-solvers", default=None,
                help="backends to benchmark (comma/space separated, or 'all')")
    g.addoption("--bench-report", default=None, help="write the summary tables (Markdown) here")


def _smoke_env() -> bool:
    return os.environ.get("FORCEQP_BENCH_SMOKE", "").strip().lower() in ("1", "true", "yes", "on")


def _config(config: pytest.Config) -> BenchConfig:
    cached = getattr(config, "_forceqp_bench", None)
    if cached is not None:
        return cached
    smoke = bool(config.getoption("--smoke")) or _smoke_env()
    raw = config.getoption("--bench-solvers")
    if raw is None:
        names = DEFAULT_SOLVERS
    elif raw.strip() == "all":
        from forceqp import solvers

        names = tuple(solvers.available())
    else:
        names = tuple(s for s in raw.replace(",", " ").split() if s)
    if smoke:
        cfg = BenchConfig(True, names, seq_steps=150, replay_rounds=1, step_duration=0.2,
                          step_rounds=1, episode_duration=0.3, episode_rounds=1,
                          report=config.getoption("--bench-report"))
    else:
        cfg = BenchConfig(False, names, seq_steps=int(round(SEQUENCE_SECONDS * 1000)), replay_rounds=5,
                          step_duration=2.0, step_rounds=3, episode_duration=30.0, episode_rounds=1,
                          report=config.getoption("--bench-report"))
    config._forceqp_bench = cfg
    return cfg


def pytest_configure(config: pytest.Config) -> None:
    config._forceqp_results = []


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    cfg = _config(metafunc.config)
    if "replay_solver" in metafunc.fixturenames:
        metafunc.parametrize("replay_solver", (DAQP_NATIVE,) + cfg.solvers)
    if "solver_name" in metafunc.fixturenames:
        metafunc.parametrize("solver_name", cfg.solvers)
    if "scenario_name" in metafunc.fixturenames:
        metafunc.parametrize("scenario_name", SCENARIOS)


@pytest.fixture(scope="session")
def bench_cfg(request: pytest.FixtureRequest) -> BenchConfig:
    return _config(request.config)


@pytest.fixture(scope="session")
def record_result(request: pytest.FixtureRequest) -> Callable[..., None]:
    """record_result(group, **row): register one row for the end-of-run tables."""
    store = request.config._forceqp_results

    def record(group: str, **row: Any) -> None:
        store.append(dict(group=group, **row))

    return record


# ---------------------------------------------------------------------------------------
# recorded sequences


@pytest.fixture(scope="session")
def sequences(bench_cfg: BenchConfig) -> dict[str, dict[str, np.ndarray]]:
    """Scenario → its recorded arrays (first ``seq_steps`` steps), loaded once per session."""
    return {name: load_sequence(name, bench_cfg.seq_steps) for name in SCENARIOS}


# ---------------------------------------------------------------------------------------
# summary tables


def _fmt(v: Any, nd: int = 1) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        if not np.isfinite(v):
            return "—"
        if abs(v) >= 1e4 or (v != 0 and abs(v) < 1e-3):
            return f"{v:.2e}"
        return f"{v:.{nd}f}"
    return str(v)


def _table(headers: list[str], rows: list[list[Any]]) -> list[str]:
    cells = [[str(h) for h in headers]] + [[_fmt(c, 2) if isinstance(c, float) else str(c) for c in r] for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    line = lambda r: "| " + " | ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(r)) + " |"
    sep = "|" + "|".join(("-" * (w[i] + 1) + ":") if i else ("-" * (w[i] + 2)) for i in range(len(w))) + "|"
    return [line(cells[0]), sep] + [line(r) for r in cells[1:]]


def _pooled(rows: list[dict], key: str) -> dict[str, np.ndarray]:
    by: dict[str, list[np.ndarray]] = {}
    for r in rows:
        by.setdefault(r["solver"], []).append(r[key])
    return {s: np.concatenate(v) for s, v in by.items()}


def summary_lines(results: list[dict]) -> list[str]:
    """The Markdown tables of a run (solver-only, control step, episode)."""
    out: list[str] = []
    solv = [r for r in results if r["group"] == "solvers"]
    if solv:
        call = _pooled(solv, "call_ns")
        solve = _pooled(solv, "solve_ns")
        sopt = _pooled(solv, "solve_opt_ns")
        sinf = _pooled(solv, "solve_infeas_ns")
        agg: dict[str, dict[str, float]] = {}
        for r in solv:
            a = agg.setdefault(r["solver"], dict(nonopt=0, wrong=0, err=0.0, kkt=0.0, n=0))
            a["nonopt"] += r["non_optimal"]
            a["wrong"] += r["wrong"]
            a["n"] += r["n"]
            if np.isfinite(r["max_err"]):
                a["err"] = max(a["err"], r["max_err"])
            a["kkt"] = max(a["kkt"], r["kkt_max"]) if r["kkt_max"] is not None else a["kkt"]
        q = lambda v, p: float(np.percentile(v, p)) if len(v) else float("nan")
        D = solve.get(DAQP_NATIVE)
        d_med, d_p99 = (q(D, 50), q(D, 99)) if D is not None else (None, None)
        d_opt = q(sopt[DAQP_NATIVE], 99) if DAQP_NATIVE in sopt else None
        dc_med = q(call[DAQP_NATIVE], 50) if DAQP_NATIVE in call else None
        ratio = lambda v, d: v / d if d else None
        rows = []
        for s in sorted(solve, key=lambda s: np.median(solve[s])):
            med, p99, popt = q(solve[s], 50), q(solve[s], 99), q(sopt[s], 99)
            imed, ip99 = q(sinf[s], 50), q(sinf[s], 99)
            cmed, cp99 = q(call[s], 50), q(call[s], 99)
            a = agg[s]
            rows.append([
                s, med / 1e3, p99 / 1e3, popt / 1e3, ratio(med, d_med), ratio(p99, d_p99), ratio(popt, d_opt),
                imed / 1e3, ip99 / 1e3,
                cmed / 1e3, cp99 / 1e3, ratio(cmed, dc_med),
                a["n"], a["nonopt"], a["wrong"], a["err"], a["kkt"] if s == "reference" else "—",
            ])
        cores = [r["core_med_us"] for r in solv if r["solver"] == DAQP_NATIVE and r.get("core_med_us") is not None]
        out.append("Solver-only replay: per-solve times in µs, pooled over the recorded sequences of "
                   f"{', '.join(SCENARIOS)} (first step of each replay excluded). 'solve' = the "
                   "backend's own solve_ns (its native call; for daqp-native Model.update + "
                   "Model.solve); 'p99 opt' = p99 over the steps the recording marks optimal; "
                   "'infeas' = median/p99 over the steps the recording marks infeasible (the "
                   "reference computes the least-squares compromise there); "
                   "'call' = wall time of backend.solve() (data update, wrapper, checks). Ratios are "
                   "to daqp-native in this run. 'wrong' = steps a backend called optimal that are "
                   "more than 1e-6 from the reference x.")
        if cores:
            out.append("")
            out.append(f"(DAQP's own C-core solve_time, median over the sequences: {np.median(cores):.2f} µs.)")
        out.append("")
        out += _table(["backend", "solve med", "solve p99", "p99 opt", "med/DAQP", "p99/DAQP",
                       "p99 opt/DAQP", "infeas med", "infeas p99", "call med", "call p99", "call med/DAQP", "solves",
                       "non-optimal", "wrong", "max err vs ref", "ref KKT max"], rows)
        # per-scenario median ratio matrix
        scen = [s for s in SCENARIOS if any(r["scenario"] == s for r in solv)]
        med: dict[tuple[str, str], float] = {(r["solver"], r["scenario"]): float(np.median(r["solve_ns"])) for r in solv}
        rows = []
        for s in sorted(solve, key=lambda s: np.median(solve[s])):
            row: list[Any] = [s]
            for sc in scen:
                v = med.get((s, sc))
                dv = med.get((DAQP_NATIVE, sc))
                row.append(f"{v / 1e3:.1f} ({v / dv:.2f}×)" if v is not None and dv else _fmt(v))
            rows.append(row)
        out.append("")
        out.append("Per scenario: median solve µs (ratio to DAQP native on the same sequence).")
        out.append("")
        out += _table(["backend"] + scen, rows)
    inter = [r for r in results if r["group"] == "interleaved"]
    if inter:
        out.append("")
        out.append("reference vs DAQP native, interleaved (each step solved by both, one right after "
                   "the other): 'solve' µs, median and p99, and their ratios (the issue-5 target: "
                   "median ≤ 0.6, p99 ≤ 1).")
        out.append("")
        rows = []
        for r in inter + [dict(scenario="(pooled)", ref_ns=np.concatenate([r["ref_ns"] for r in inter]),
                               daqp_ns=np.concatenate([r["daqp_ns"] for r in inter]))]:
            rm, dm = float(np.median(r["ref_ns"])), float(np.median(r["daqp_ns"]))
            rp, dp = float(np.percentile(r["ref_ns"], 99)), float(np.percentile(r["daqp_ns"], 99))
            rows.append([r["scenario"], rm / 1e3, dm / 1e3, rm / dm, rp / 1e3, dp / 1e3, rp / dp])
        out += _table(["sequence", "reference med", "DAQP med", "med ratio", "reference p99", "DAQP p99",
                       "p99 ratio"], rows)
    step = [r for r in results if r["group"] == "step"]
    if step:
        out.append("")
        out.append("Control step (circle): 'period' = median/p99 µs between consecutive steps (the whole "
                   "step: loop + solver + trace row + integration); 'loop' = period minus the "
                   "backend.solve() call; 'solve' = the backend's solve_us; wall = Simulation.run / steps.")
        out.append("")
        rows = [[r["solver"], r["period_med"], r["period_p99"], r["loop_med"], r["loop_p99"], r["solve_med"],
                 r["step_us_med"], r["wall_per_step"], r["steps"]] for r in step]
        out += _table(["backend", "period med", "period p99", "loop med", "loop p99", "solve med",
                       "trace step_us med", "wall/step", "steps"], rows)
    phys = [r for r in results if r["group"] == "physics"]
    if phys:
        out.append("")
        out.append("Physics step (circle-mujoco, MuJoCo plant): 'period' = median/p99 µs between "
                   "consecutive steps (sense → control → trace row → plant.step, the issue-12 "
                   "'control step + physics'); 'physics' = the plant.step call (two MuJoCo steps); "
                   "'control' = period − physics.")
        out.append("")
        rows = [[r["solver"], r["period_med"], r["period_p99"], r["physics_med"], r["physics_p99"],
                 r["control_med"], r["steps"]] for r in phys]
        out += _table(["backend", "period med", "period p99", "physics med", "physics p99",
                       "control med", "steps"], rows)
    epi = [r for r in results if r["group"] == "episode"]
    if epi:
        out.append("")
        out.append("Episode (rhodonea): wall s of simulate() (trace DataFrame included); deadline "
                   "misses = steps with step_us > 1000.")
        out.append("")
        rows = [[r["solver"], r["duration"], r["wall_s"], r["step_med"], r["step_p99"], r["step_max"],
                 r["misses"], r["fallbacks"], r["diverged"]] for r in epi]
        out += _table(["backend", "sim s", "wall s", "step_us med", "step_us p99", "step_us max",
                       "deadline misses", "fallbacks", "diverged"], rows)
    cli = [r for r in results if r["group"] == "cli"]
    if cli:
        out.append("")
        for r in cli:
            out.append(f"CLI: `{r['command']}`: {r['wall_s']:.2f} s wall (exit {r['rc']})")
    return out


def machine_lines() -> list[str]:
    lines = [f"python {platform.python_version()}, {platform.platform()}"]
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout.splitlines()
        keep = ("Architecture", "CPU(s):", "Model name", "Thread(s) per core", "CPU MHz", "L2 cache", "L3 cache")
        lines += [" ".join(l.split()) for l in lscpu if l.startswith(keep)]
    except (OSError, subprocess.SubprocessError):
        pass
    return lines


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    results = getattr(config, "_forceqp_results", None)
    if not results:
        return
    cfg = _config(config)
    lines = summary_lines(results)
    tr = terminalreporter
    tr.section(f"forceqp benchmark summary ({'smoke' if cfg.smoke else 'full'} mode)")
    for l in machine_lines():
        tr.write_line(l)
    tr.write_line("")
    for l in lines:
        tr.write_line(l)
    if cfg.report:
        Path(cfg.report).write_text("\n".join(lines) + "\n", encoding="utf-8")
        tr.write_line(f"(tables written to {cfg.report})")
