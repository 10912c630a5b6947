"""Mutation testing of the modules that carry the math and the contracts, module by module, on
demand (not in .ci/run: it is slow). benchmarks/README.md, "Mutation testing", has the scores.

    python benchmarks/mutation.py                       # every module below
    python benchmarks/mutation.py control/recovery.py   # one (or a few)
    python benchmarks/mutation.py --list                # the modules and their tests

Uses mutmut 2 (``pip install "mutmut==2.5.1"``; mutmut 3 skips every decorated function, so
it never mutates the numba kernels, where the math is). mutmut 2 edits the source in place, so
this script copies the working tree (tracked and unignored files) to a scratch folder
(``--workdir``, default $TMPDIR/forceqp-mutation) and runs there; the checkout is never touched.
For each module, only the tests that cover it run against each mutant (``pytest -x``), with
NUMBA_DISABLE_JIT=1 for a module that has numba kernels (a mutated kernel then runs as Python
instead of being recompiled per mutant; its tests are the unit ones, which stay fast without the
JIT). Prints killed / total per module and writes the surviving mutants' diffs to
WORKDIR/survivors/<module>.diff.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: module (under src/forceqp/) -> (the tests that cover it, NUMBA_DISABLE_JIT)
MODULES: dict[str, tuple[list[str], bool]] = {
    "control/recovery.py": ([f"tests/control/test_recovery.py::test_{t}" for t in (
        "state_codes_are_the_issues", "state_machine_on_synthetic_readings",
        "a_short_dip_or_a_dropout_does_not_start_a_search",
        "penetrating_the_believed_surface_without_force_starts_a_search",
        "the_threshold_and_the_surface_are_strict",
        "coming_back_above_the_believed_surface_restarts_the_timer")], False),
    "control/bounds.py": (["tests/control/test_bounds.py", "tests/control/test_kernel_twins.py"], True),
    "solvers/residual.py": (["tests/solvers/test_native_adapters.py::test_residuals_against_numpy",
                             "tests/solvers/test_native_adapters.py::test_residuals_of_a_non_finite_x_are_infinite",
                             "tests/control/test_kernel_twins.py"], True),
    "solvers/check.py": (["tests/solvers/test_backend_input.py", "tests/solvers/test_native_adapters.py"], True),
    "adaptation/rls.py": (["tests/adaptation/test_laws.py"], True),
    "adaptation/normalized.py": (["tests/adaptation/test_laws.py"], True),
    "adaptation/chapter.py": (["tests/adaptation/test_laws.py", "tests/adaptation/test_adaptation.py"], True),
    "adaptation/base.py": (["tests/adaptation/test_laws.py"], True),
    "plants/contact.py": (["tests/plants/test_contact.py"], True),
    "control/admittance.py": (["tests/e2e/test_user_loop.py", "tests/e2e/test_laws_closed_loop.py"], False),
    "plants/kinematic.py": (["tests/loop/test_loop.py"], False),
    "control/controller.py": (["tests/e2e/test_user_loop.py", "tests/control/test_recovery.py",
                               "tests/e2e/test_laws_closed_loop.py"], False),
    "bench/metrics.py": (["tests/bench/test_metrics.py"], False),
    "bench/claims.py": (["tests/bench/test_claims.py"], False),
}


def copy_tree(dest: Path) -> None:
    """The working tree's tracked and unignored files (uncommitted edits included) into dest."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                           cwd=REPO, check=True, capture_output=True).stdout.split(b"\0")
    for f in files:  # (over an earlier copy: its numba caches stay valid, copy2 keeps mtimes)
        if not f:
            continue
        src = REPO / os.fsdecode(f)
        if src.is_file():
            (dest / os.fsdecode(f)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / os.fsdecode(f))


def run_module(module: str, work: Path) -> tuple[int, int, int, int]:
    """mutmut over one module; returns (killed, timeout, survived, total)."""
    tests, no_jit = MODULES[module]
    cache = work / ".mutmut-cache"
    if cache.exists():
        cache.unlink()
    # mutmut 2 counts only exit code 1 as a kill: a mutant that breaks the import (pytest's
    # exit code 2, a collection error) would "survive"; every failure is made exit code 1
    runner = (f"sh -c 'env PYTHONPATH=src{' NUMBA_DISABLE_JIT=1' if no_jit else ''} {sys.executable} -m pytest "
              f"-x -q -p no:cacheprovider {' '.join(tests)} || exit 1'")
    mutmut = str(Path(sys.executable).with_name("mutmut"))
    subprocess.run([mutmut, "run", "--paths-to-mutate", f"src/forceqp/{module}", "--tests-dir", "tests",
                    "--runner", runner, "--no-progress",
                    # (@njit removed changes the speed, not a result: not a behaviour to test)
                    "--disable-mutation-types", "decorator"], cwd=work)
    out = subprocess.run([mutmut, "results"], cwd=work, capture_output=True, text=True).stdout
    counts = {k: 0 for k in ("Killed", "Timeout", "Suspicious", "Survived", "Skipped")}
    for m in re.finditer(r"^(Killed|Timeout|Suspicious|Survived|Skipped)[^(\n]*\((\d+)\)", out, re.M):
        counts[m.group(1)] = int(m.group(2))
    # mutmut results lists only the non-killed ones: killed = total - the rest
    ids = subprocess.run([mutmut, "result-ids", "killed"], cwd=work, capture_output=True, text=True).stdout.split()
    counts["Killed"] = len(ids)
    (work / "survivors").mkdir(exist_ok=True)
    diffs = subprocess.run([mutmut, "show", "all"], cwd=work, capture_output=True, text=True).stdout
    (work / "survivors" / (module.replace("/", ".") + ".diff")).write_text(diffs)
    total = sum(counts.values())
    return counts["Killed"], counts["Timeout"] + counts["Suspicious"], counts["Survived"], total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("modules", nargs="*", help="modules under src/forceqp/ (default: all)")
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "forceqp-mutation")
    ap.add_argument("--list", action="store_true")
    args = ap.parse_args(argv)
    if args.list:
        for m, (tests, no_jit) in MODULES.items():
            print(f"{m}: {' '.join(tests)}{'  (NUMBA_DISABLE_JIT=1)' if no_jit else ''}")
        return 0
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        print(f"unknown modules {unknown}; known: {', '.join(MODULES)}", file=sys.stderr)
        return 2
    copy_tree(args.workdir)
    rows = []
    for m in args.modules or list(MODULES):
        k, t, s, n = run_module(m, args.workdir)
        rows.append((m, k, t, s, n))
        print(f"{m}: killed {k} (+{t} timeout/suspicious), survived {s}, total {n}", flush=True)
    print("\n| module | killed / total | timeout | survived |\n| --- | --- | --- | --- |")
    for m, k, t, s, n in rows:
        print(f"| {m} | {k} / {n} | {t} | {s} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
