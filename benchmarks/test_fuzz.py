"""The fuzz of every QP-solver backend at scale: ≥ 10 000 step problems in full mode.

Same generator and oracle as tests/solvers/test_fuzz.py (:mod:`forceqp.bench.fuzz`): the eight families
(feasible with inactive / active bounds, infeasible, near-singular θ, degenerate boxes, scaled
b, dense P with a linear term (on ``fuzz.DENSE_BACKENDS`` only), bad input), every QP backend (reference, osqp, proxqp, clarabel, qpsolvers:<each
installed>, rnn-converged), both profiles, fresh (a new backend per problem) and warm (one
backend object over the whole interleaved sequence). Oracle: scipy's LP for r* (min over the
box of ‖A x − b‖∞), DAQP / Clarabel called directly, KKT-checked, for x*.

Writes the counts (per backend × family: crashes / optimal-but-wrong (‖x − x*‖∞ > 1e-6) /
false infeasible, and bad input accepted; then per backend × profile × mode) as Markdown to
``$FORCEQP_FUZZ_REPORT`` (default ``.benchmarks/fuzz_counts.md``), with the command's sizes and
the machine. Full mode: 1430 problems per family (11 440); smoke mode (``FORCEQP_BENCH_SMOKE=1``
or ``--smoke``): 3 per family.

Asserted after the file is written: the table covers every backend × family with the
expected number of solves; no crash; no bad input accepted by any backend (issue 10's
"done when").
"""

from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path

from forceqp.bench import fuzz
from forceqp.solvers import CHECK_TOL

SEED = 10
PER_FAMILY_FULL = 1430  # × 8 families = 11 440 problems
PER_FAMILY_SMOKE = 3


def _machine() -> str:
    cpu = ""
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout.splitlines():
            if line.startswith(("Model name", "CPU(s):")):
                cpu += " " + " ".join(line.split())
    except (OSError, subprocess.SubprocessError):
        pass
    return f"python {platform.python_version()}, {platform.platform()};{cpu}"


def test_fuzz_counts(bench_cfg):
    per_family = PER_FAMILY_SMOKE if bench_cfg.smoke else PER_FAMILY_FULL
    t0 = time.perf_counter()
    cases = fuzz.generate(SEED, per_family)
    oracles = {c.index: fuzz.oracle(c.problem) for c in cases if c.bad is None}
    names = fuzz.qp_backends()
    outcomes = []
    for name in names:
        for profile in ("default", "high"):
            for mode in ("fresh", "warm"):
                outcomes += fuzz.run(name, profile, mode, fuzz.cases_for(name, cases), oracles)
    wall = time.perf_counter() - t0
    table = fuzz.counts(outcomes, cases, oracles, CHECK_TOL)
    by_setting = fuzz.counts(outcomes, cases, oracles, CHECK_TOL, key=fuzz.by_setting)
    known = sum(o.x_star is not None for o in oracles.values())
    feasible = sum(o.feasible for o in oracles.values())
    lines = [
        f"Fuzz: seed {SEED}, {per_family} problems per family × {len(fuzz.FAMILIES)} families = "
        f"{len(cases)} problems; {len(names)} backends × 2 profiles × fresh/warm = {len(outcomes)} solves; "
        f"{wall:.0f} s wall. Oracle: {feasible} of {len(oracles)} valid problems feasible (LP r* ≤ "
        f"{fuzz.FEASIBLE_TOL:g}), x* known (KKT-checked DAQP or Clarabel) on {known}.",
        f"Machine: {_machine()}",
        "",
        "Per backend × family, pooled over profiles and fresh/warm: crashes / optimal-but-wrong "
        f"(‖x − x*‖∞ > {fuzz.WRONG_TOL:g}) / false infeasible; bad input: crashes / accepted (status "
        "other than error).",
        "",
        *fuzz.markdown_table(table),
        "",
        "Per backend × profile and mode, pooled over families (same three counts).",
        "",
        *fuzz.markdown_table(by_setting, fuzz.SETTINGS_COLUMNS),
    ]
    out = Path(os.environ.get("FORCEQP_FUZZ_REPORT", ".benchmarks/fuzz_counts.md"))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))

    for name in names:
        for fam in fuzz.FAMILIES:
            if fam == "dense" and name not in fuzz.DENSE_BACKENDS:
                continue
            assert table[(name, fam)]["solves"] == 4 * per_family, (name, fam)
    crashes = {k: r["crashes"] for k, r in table.items() if r["crashes"]}
    assert not crashes, crashes
    accepted = {k[0]: r["bad_accepted"] for k, r in table.items() if r["bad_accepted"]}
    assert not accepted, f"bad input accepted: {accepted}"
