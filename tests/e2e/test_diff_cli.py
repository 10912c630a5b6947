"""forceqp diff on real folders: a short `forceqp run` against itself and against a fresh
run of the same cell passes the strictest value gate (the closed loop is deterministic); the
same folder with one value perturbed past the threshold fails it (exit 1); the committed
results/ against a fresh bench of one chapter cell, both ways."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

from forceqp.cli import main

RUN = ["run", "circle", "--solver", "reference", "--duration", "0.2", "--no-figures"]


def test_run_folder_against_itself_and_a_fresh_run_then_perturbed(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([*RUN, "--out", str(a)]) == 0
    assert main([*RUN, "--out", str(b)]) == 0
    capsys.readouterr()

    assert main(["diff", str(a), str(a), "--fail-above", "rel=0,abs=0,timing=1", "--fail-on-missing"]) == 0
    out = capsys.readouterr().out
    assert "1 cells matched" in out and "0 of " in out and "values differ, 0 of 7 timing values" in out

    # a fresh run: every non-timing value is the same (timing is the machine's, not gated here)
    assert main(["diff", str(a), str(b), "--fail-above", "rel=0,abs=0", "--fail-on-missing"]) == 0
    assert " 0 of " in capsys.readouterr().out

    # perturb one value of a copy by 1e-5 relative: past rel=1e-6 (abs 1e-9 is far smaller)
    c = tmp_path / "c"
    shutil.copytree(a, c)
    with open(c / "summary.csv", newline="", encoding="utf-8") as fh:
        head, row = list(csv.reader(fh))
    i = head.index("kp_hat_final")
    old = float(row[i])
    row[i] = repr(old * (1 + 1e-5))
    with open(c / "summary.csv", "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows([head, row])
    assert main(["diff", str(a), str(c), "--fail-above", "rel=1e-6,abs=1e-9,timing=1.5"]) == 1
    captured = capsys.readouterr()
    assert "kp_hat_final" in captured.out and "+0.001%" in captured.out
    assert "FAIL: 1 past rel=1e-06,abs=1e-09,timing=1.5" in captured.err
    assert main(["diff", str(a), str(c), "--fail-above", "rel=1e-4"]) == 0


def test_committed_results_against_a_fresh_bench_cell(tmp_path, capsys):
    """The issue's CI gate: a fresh bench of one chapter cell (fixed-point-pjmi × reference,
    its full 5 s) reproduces the committed results/ row on every non-timing column (the
    chapter's scenarios are bit-for-bit reproducible); the same row perturbed past the
    threshold fails the gate."""
    root = Path(__file__).resolve().parents[2]
    fresh = tmp_path / "fresh"
    assert main(["bench", "--scenarios", "fixed-point-pjmi", "--solvers", "reference", "--out", str(fresh),
                 "--no-figures", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["diff", str(root / "results"), str(fresh), "--fail-above", "rel=1e-6,abs=1e-9"]) == 0
    out = capsys.readouterr().out
    assert "1 cells matched" in out and " 0 of " in out

    with open(fresh / "summary.csv", newline="", encoding="utf-8") as fh:
        head, row = list(csv.reader(fh))
    i = head.index("kp_hat_final")
    assert float(row[i]) > 0
    row[i] = repr(float(row[i]) * (1 + 1e-5))
    with open(fresh / "summary.csv", "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows([head, row])
    assert main(["diff", str(root / "results"), str(fresh), "--fail-above", "rel=1e-6,abs=1e-9"]) == 1
    assert "kp_hat_final" in capsys.readouterr().err
