"""The ``forceqp`` command line.

    forceqp solvers                      installed backends with versions
    forceqp scenarios                    shipped scenarios with their descriptions
    forceqp robots                       shipped robots: name, DOF, end-effector frame, source
    forceqp laws                         adaptation laws, one line each
    forceqp objectives                   step-QP objectives, one line each with the math
    forceqp run SCENARIO --solver NAME [--profile default|high] [--duration S] [--dt S]
                [--set key=value ...] [--relaxed] [--no-figures] --out DIR
    forceqp bench [--scenarios ...] [--solvers ...] [--profile ...] [--laws ...] [--objectives ...]
                  [--duration S] [--out DIR]
                  [--jobs N | --scheduler ADDRESS] [--rerun] [--quiet] [--no-figures]
    forceqp plot DIR                     redraw the figures of a run or bench folder
    forceqp sweep SCENARIO --samples N --solvers ... [--laws ...] [--objectives ...] [--duration S]
                  [--seed S] [--profile P]
                  [--jobs N | --scheduler ADDRESS] [--accuracy] [--quiet] --out DIR
    forceqp export SCENARIO [--duration S] [--dt S] [--solver NAME] [--profile P] --out FILE.npz
    forceqp replay RUN_DIR [--out FILE.html]
    forceqp diff A B [--fail-above rel=R,abs=E,timing=T] [--fail-on-missing] [--all]

Every :class:`~forceqp.errors.ForceQPError` and every usage error prints one line on stderr
and exits with status 2; files are written atomically, so nothing half-written is left.
The heavy optional parts are imported where they are used (matplotlib by the figures, pandas by
the tools that read traces): ``run --no-figures`` never imports matplotlib.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import adaptation, solvers
from .control import objectives
from .version import __version__
from .bench import diff, export, figures, matrix, replay, sweep
from .bench import io as fio
from .bench.provenance import build_meta, now_iso
from .bench.terminal import result_table
from .errors import ForceQPError
from .robots.registry import shipped
from .scenario import shipped_scenarios
from .solvers.base import PROFILES

PROG = "forceqp"

#: qpsolvers solver name → PyPI package (for ``forceqp solvers``)
_QPSOLVERS_PYPI = {"clarabel": "clarabel", "daqp": "daqp", "highs": "highspy", "osqp": "osqp",
                   "piqp": "piqp", "proxqp": "proxsuite", "quadprog": "quadprog", "scs": "scs",
                   "cvxopt": "cvxopt", "ecos": "ecos", "gurobi": "gurobipy", "mosek": "mosek",
                   "qpalm": "qpalm", "qpoases": "qpoases", "hpipm": "hpipm", "kvxopt": "kvxopt",
                   "qpswift": "qpswift", "sip": "sip-python"}


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line on stderr, exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {_one_line(message)}\n")
        sys.exit(2)


def _one_line(msg: Any) -> str:
    return " ".join(str(msg).split())


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _int_at_least(low: int):
    """An argparse type: an integer ≥ ``low``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {text!r}")
        return v

    return parse


_positive_int = _int_at_least(1)
_non_negative_int = _int_at_least(0)


def _key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected key=value, got {text!r}")
    return key.strip(), value.strip()


# --------------------------------------------------------------------------------------
# subcommands


def _pkg_version(pkg: str | None) -> str:

    if pkg is None:

        return f"forceqp {__version__}"
    try:
        return f"{pkg} {metadata.version(pkg)}"
    except metadata.PackageNotFoundError:
        return f"{pkg} (not installed)"


def cmd_solvers(args: argparse.Namespace) -> int:
    """List the installed backends: name, the package (and version) behind it, kind."""

    table = getattr(solvers, "_BACKENDS", {})
    rows = []
    for name in solvers.available():
        try:
            cls = solvers.backend_class(name)
        except Exception:  # a backend module that is not there: not installed
            continue
        if name.startswith(solvers.QPSOLVERS_PREFIX):
            sub = name[len(solvers.QPSOLVERS_PREFIX):]
            ver = f"{_pkg_version('qpsolvers')}, {_pkg_version(_QPSOLVERS_PYPI.get(sub, sub))}"
        else:
            ver = _pkg_version(table.get(name, (None, None, None))[2])
        kind = "exact QP" if cls.is_qp_solver else "chapter method"
        rows.append((name, ver, kind))
    w0 = max((len(r[0]) for r in rows), default=4)
    w1 = max((len(r[1]) for r in rows), default=7)
    for r in rows:
        print(f"{r[0]:<{w0}}  {r[1]:<{w1}}  {r[2]}")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    """List the shipped scenarios with their descriptions."""

    items = shipped_scenarios()
    w = max((len(n) for n in items), default=4)
    for name, desc in items.items():
        print(f"{name:<{w}}  {desc}")
    return 0


def cmd_robots(args: argparse.Namespace) -> int:
    """List the shipped robots (:func:`forceqp.robots.registry.shipped`): name, DOF, default
    end-effector frame, source."""

    rows = [(r.name, str(r.dof), r.end_effector or "-", r.source) for r in shipped()]
    head = ("name", "DOF", "end effector", "source")
    w = [max(len(x[i]) for x in (head, *rows)) for i in range(3)]
    for r in (head, *rows):
        print(f"{r[0]:<{w[0]}}  {r[1]:>{w[1]}}  {r[2]:<{w[2]}}  {r[3]}")
    return 0


def cmd_laws(args: argparse.Namespace) -> int:
    """List the adaptation laws (:func:`forceqp.adaptation.available`), one line each."""

    items = adaptation.available()
    w = max((len(n) for n in items), default=4)
    for name, desc in items.items():
        print(f"{name:<{w}}  {desc}")
    return 0


def cmd_objectives(args: argparse.Namespace) -> int:
    """List the step-QP objectives (:func:`forceqp.control.objectives.available`), one line
    each with its math."""

    items = objectives.available()
    w = max((len(n) for n in items), default=4)
    for name, desc in items.items():
        print(f"{name:<{w}}  {desc}")
    return 0


def _command_line(argv: Sequence[str]) -> str:
    return shlex.join([PROG, *argv])


def cmd_run(args: argparse.Namespace) -> int:
    """One closed-loop run into DIR: trace.csv, summary.csv, meta.json, figures."""


    settings = dict(args.set or [])
    cell = matrix.Cell(args.scenario, args.solver, args.profile, args.duration, args.dt, settings,
                      bool(args.relaxed))
    fio.check_writable_target(args.out)
    if args.replay:  # the optional extra, checked before the run
        replay.viewer_bundle_path()
    started = now_iso()
    row = matrix.run_cell(cell, args.out)
    out = Path(args.out)
    settings_used = fio.read_json(out / "cell.json").get("settings", {})
    fio.write_json(out / "meta.json", build_meta(args.command_line, started, {cell.label: settings_used}))
    if not args.no_figures:

        figures.plot_dir(out)
    if args.replay:

        print(f"replay page: {replay.write_replay(out, out / 'replay.html')}")
    print(f"{row['scenario']} / {row['solver']} ({row['profile']}): {row['steps']} steps, "
          f"pos RMSE {row['pos_rmse_m']:.3g} m, force RMSE {row['force_rmse_n']:.3g} N, "
          f"settle {row['settle_time_s']:.3g} s, violations {row['violation_steps']}, "
          f"failures {row['failures']}, solve median {row['solve_us_median']:.3g} us -> {out}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """The matrix (forceqp.bench.run_bench)."""

    res = matrix.run_bench(scenarios=args.scenarios, solver_names=args.solvers, profiles=args.profile,
                          duration=args.duration, out=args.out, jobs=args.jobs, rerun=args.rerun,
                          quiet=args.quiet, figures=not args.no_figures, command=args.command_line,
                          scheduler=args.scheduler, laws=args.laws,
                          objective_names=args.objectives)

    report = Path(res.out) / "README.md"
    if not args.quiet:

        print(result_table(res.rows))
        print(f"{len(res.rows)} cells in {res.out}/summary.csv ({res.ran} run, {res.skipped} reused) "
              f"in {res.wall_s:.1f} s; closed loop {res.steps_per_s:,.0f} steps/s per worker")
    print(report)
    for label, msg in res.failed:
        print(f"{PROG}: cell {label} failed: {_one_line(msg)}", file=sys.stderr)
    return 1 if res.failed else 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """Monte Carlo sweep (forceqp.bench.sweep.run_sweep)."""


    t0 = time.monotonic()
    res = sweep.run_sweep(args.scenario, args.samples, args.solvers, args.out, duration=args.duration,
                          seed=args.seed, jobs=args.jobs, scheduler=args.scheduler, profile=args.profile,
                          quiet=args.quiet, accuracy=args.accuracy, command=args.command_line,
                          laws=args.laws, objective_names=args.objectives)
    if not args.quiet:
        print(f"sweep: {res.ran} tasks run, {res.reused} reused, {time.monotonic() - t0:.1f} s; "
              f"closed loop {res.steps_per_s:,.0f} steps/s per worker; "
              f"wrote {Path(args.out) / 'sweep.csv'} and {Path(args.out) / 'robustness.csv'}",
              file=sys.stderr)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """The recorded step problems of a run as .npz (forceqp.bench.export.export_problems)."""


    path = export.export_problems(args.scenario, duration=args.duration, out=args.out,
                                  solver=args.solver, dt=args.dt, profile=args.profile)
    with np.load(path) as data:
        steps = data["P"].shape[0]
        bad = int((data["status"] != "optimal").sum())
    print(f"wrote {path}: {steps} steps, {bad} non-optimal (x = least-squares compromise there)")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """Redraw the figures of a run or bench folder from its saved traces."""

    paths = figures.plot_dir(args.dir, jobs=args.jobs)
    for p in paths:
        print(p)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """A self-contained 3-D replay page of a run (:func:`forceqp.bench.replay.write_replay`)."""
    replay.viewer_bundle_path()  # the optional extra first
    out = args.out if args.out else replay.default_out(args.run_dir)
    path = replay.write_replay(args.run_dir, out, scenario=args.scenario, fps=args.fps)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


def cmd_diff(args: argparse.Namespace) -> int:
    """Two bench or run folders compared cell by cell (:mod:`forceqp.bench.diff`); exit 1
    when the ``--fail-above`` gate (or ``--fail-on-missing``) fails."""
    gate = diff.Gate.parse(args.fail_above) if args.fail_above is not None else None
    d = diff.compare(args.a, args.b)
    print(diff.format_diff(d, gate, show_all=args.all))
    if gate is None and not args.fail_on_missing:
        return 0
    failed = d.failures(gate or diff.Gate(), fail_on_missing=args.fail_on_missing)
    what = " and ".join(x for x in (str(gate) if gate else "", "--fail-on-missing" if args.fail_on_missing else "") if x)
    if failed:
        print(f"{PROG} diff: FAIL: {len(failed)} past {what}; first: {failed[0]}", file=sys.stderr)
        return 1
    print(f"{PROG} diff: pass ({what})")
    return 0


# --------------------------------------------------------------------------------------
# parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every command."""

    parser = _Parser(prog=PROG, description="The per-step QP of robot force control and a closed-loop "
                                            "benchmark of its solvers (chapter 3, §3.4).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("solvers", help="installed backends with versions")
    p.set_defaults(func=cmd_solvers)

    p = sub.add_parser("scenarios", help="shipped scenarios with their descriptions")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("robots", help="shipped robots: name, DOF, end-effector frame, source")
    p.set_defaults(func=cmd_robots)

    p = sub.add_parser("laws", help="adaptation laws, one line each")
    p.set_defaults(func=cmd_laws)

    p = sub.add_parser("objectives", help="step-QP objectives, one line each with the math")
    p.set_defaults(func=cmd_objectives)

    p = sub.add_parser("run", help="one closed-loop run: trace.csv, summary.csv, meta.json, figures")
    p.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or path to a TOML file")
    p.add_argument("--solver", required=True, metavar="NAME", help="backend (see `forceqp solvers`)")
    p.add_argument("--profile", default="default", choices=PROFILES, help="settings profile (default: default)")
    p.add_argument("--duration", type=_positive_float, default=None, metavar="S",
                   help="simulated time (s); default: the scenario's")
    p.add_argument("--dt", type=_positive_float, default=None, metavar="S",
                   help="control period (s); default: the scenario's")
    p.add_argument("--set", type=_key_value, action="append", metavar="KEY=VALUE",
                   help="backend setting (repeatable), e.g. --set max_iter=4000")
    p.add_argument("--relaxed", action="store_true", help="solve the relaxed (slack) variant of (3.10)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--replay", action="store_true", help="also write DIR/replay.html, a 3-D replay page")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("bench", help="the matrix scenarios x backends -> summary.csv, traces, figures")
    p.add_argument("--scenarios", nargs="+", default=None, metavar="SCENARIO",
                   help="scenarios (default: every shipped one: the chapter's five, the robot and the physics scenarios)")
    p.add_argument("--solvers", nargs="+", default=None, metavar="NAME",
                   help="backends (default: rnn osqp proxqp clarabel pjmi reference)")
    p.add_argument("--profile", nargs="+", default=["default"], choices=PROFILES,
                   help="settings profile(s) (default: default)")
    p.add_argument("--laws", nargs="+", default=None, metavar="LAW",
                   help="adaptation laws (see `forceqp laws`; default: each scenario's own)")
    p.add_argument("--objectives", nargs="+", default=None, metavar="OBJECTIVE",
                   help="step-QP objectives (see `forceqp objectives`; default: each scenario's own)")
    p.add_argument("--duration", type=_positive_float, default=None, metavar="S",
                   help="simulated time of every scenario (s); default: each scenario's")
    p.add_argument("--out", default="results", metavar="DIR", help="output folder (default: results/)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", type=_positive_int, default=None, metavar="N",
                   help="parallel worker processes (default 1: in this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the cells on a Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--rerun", action="store_true", help="rerun cells already done")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("plot", help="redraw the figures of a run or bench folder from its traces")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--jobs", type=_positive_int, default=1, metavar="N", help="parallel processes")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser(
        "sweep", help="Monte Carlo sweep over the unknowns (stiffness, damping, lengths, θ0, noise)",
        description="Draw N samples of the unknowns, run each with every listed backend, write "
                    "DIR/sweep.csv, DIR/robustness.csv and DIR/READING.md (resumable: finished tasks in DIR/tasks/).")
    p.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or path to a TOML file")
    p.add_argument("--samples", type=_positive_int, required=True, metavar="N", help="number of samples")
    p.add_argument("--solvers", nargs="+", required=True, metavar="NAME", help="backends to run")
    p.add_argument("--laws", nargs="+", default=None, metavar="LAW",
                   help="adaptation laws (see `forceqp laws`; default: the scenario's own)")
    p.add_argument("--objectives", nargs="+", default=None, metavar="OBJECTIVE",
                   help="step-QP objectives (see `forceqp objectives`; default: the scenario's own)")
    p.add_argument("--duration", type=_positive_float, default=None, metavar="S", help="override the duration (s)")
    p.add_argument("--seed", type=_non_negative_int, default=0, metavar="S", help="master seed (default 0)")
    p.add_argument("--profile", default="default", choices=PROFILES, help="settings profile (default: default)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--jobs", type=_positive_int, default=None, metavar="N",
                   help="local worker processes (default: all cores; 1: in this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--accuracy", action="store_true",
                   help="also check every step against the reference (sol_err_*, obj_gap_*; ~2x cost)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "export", help="write a scenario's recorded per-step QPs (P, q, A, b, lb, ub, x) to an .npz file",
        description="Run SCENARIO's closed loop with a backend in the loop and write every step's "
                    "QP (3.10) as stacked arrays P, q, A, b, lb, ub plus the reference solution x "
                    "and its status (format: forceqp.bench.export docstring).")
    p.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or path to a TOML file")
    p.add_argument("--duration", type=_positive_float, default=None, metavar="S", help="override the duration (s)")
    p.add_argument("--dt", type=_positive_float, default=None, metavar="S", help="override the control period (s)")
    p.add_argument("--solver", default="reference", metavar="NAME", help="backend in the loop (default: reference)")
    p.add_argument("--profile", default="default", choices=PROFILES, help="settings profile of that backend")
    p.add_argument("--out", required=True, metavar="FILE.npz", help="output file")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("replay", help="write a self-contained 3-D replay page (HTML) of a run",
                       description="Write one self-contained HTML page that animates a run: the arm, "
                                   "the surface, the desired and actual tool paths and the contact "
                                   "force, with play/pause and a time slider.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a `forceqp run ... --out DIR` folder (or its trace.csv)")
    p.add_argument("--out", default=None, metavar="FILE.html", help="output page (default: RUN_DIR/replay.html)")
    p.add_argument("--scenario", default=None, metavar="SCENARIO",
                   help="the run's scenario (default: the one its cell.json / meta.json names)")
    p.add_argument("--fps", type=_positive_float, default=replay.DEFAULT_FPS, metavar="N",
                   help=f"replay frames per simulated second (default {replay.DEFAULT_FPS:g})")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("diff", help="compare two bench or run folders cell by cell (a CI gate with --fail-above)",
                       description="Compare the summary.csv of two bench or run folders cell by cell on every "
                                   "column: relative and absolute changes of numbers, timing columns as ratios "
                                   "B/A, text exactly; rows matched on (scenario, solver, profile, adaptation"
                                   "[, objective]). Exit 1 when --fail-above is given and a value is past it.")
    p.add_argument("a", metavar="A", help="bench or run folder (or its summary.csv): the baseline")
    p.add_argument("b", metavar="B", help="bench or run folder (or its summary.csv): the candidate")
    p.add_argument("--fail-above", default=None, metavar="rel=R,abs=E,timing=T",
                   help="fail (exit 1) when a number changes by more than R relative AND E absolute "
                        "(either may be left out), any text changes (with rel or abs), or a timing "
                        "value grows more than T-fold, e.g. rel=1e-6,abs=1e-9,timing=1.5")
    p.add_argument("--fail-on-missing", action="store_true",
                   help="also fail when a cell or a column is present in one side only")
    p.add_argument("--all", action="store_true", help="list every differing value and every timing cell")
    p.set_defaults(func=cmd_diff)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``forceqp`` console script; returns the exit status."""

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (status 2) and --help (status 0)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    args.command_line = _command_line(argv)
    try:
        return int(args.func(args) or 0)
    except ForceQPError as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (forceqp diff A B | head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
