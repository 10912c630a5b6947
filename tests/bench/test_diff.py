"""forceqp diff (forceqp.bench.diff): matching, the changes of numbers, timing and text, the
gate's syntax and semantics, the terminal table, the CLI's exit codes and its one-line errors.
Every expected change is computed here by hand from the values written into the files."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from forceqp.bench import diff
from forceqp.cli import main
from forceqp.errors import DiffError

HEAD = ["scenario", "robot", "solver", "profile", "adaptation", "steps", "pos_rmse_m", "force_rmse_n",
        "solve_us_median", "deadline_misses"]
ROWS = [
    ["circle", "iiwa-dh", "reference", "default", "chapter", "20000", "1.5e-06", "0.95", "2.0", "0"],
    ["circle", "iiwa-dh", "osqp", "default", "chapter", "20000", "1.6e-06", "0.95", "40.0", "3"],
    ["rhodonea", "iiwa-dh", "reference", "default", "chapter", "30000", "1.4e-06", "nan", "2.5", "1"],
]


def write(folder: Path, rows, head=HEAD) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "summary.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        w.writerows(rows)
    return folder


def perturbed(rows, i, column, value, head=HEAD):
    out = [list(r) for r in rows]
    out[i][head.index(column)] = value
    return out


def test_identical_folders_have_no_change_and_pass_the_strictest_gate(tmp_path):
    a, b = write(tmp_path / "a", ROWS), write(tmp_path / "b", ROWS)
    d = diff.compare(a, b)
    assert d.key == ("scenario", "solver", "profile", "adaptation")
    assert len(d.matched) == 3 and not d.only_a and not d.only_b
    assert d.compared == 3 * (len(HEAD) - 4 - 2)  # two timing columns
    assert d.changes == ()
    assert d.failures(diff.Gate(rel=0.0, abs=0.0, timing=1.0), fail_on_missing=True) == []
    assert main(["diff", str(a), str(b), "--fail-above", "rel=0,abs=0,timing=1", "--fail-on-missing"]) == 0


def test_number_changes_relative_and_absolute(tmp_path):
    a = write(tmp_path / "a", ROWS)
    b = write(tmp_path / "b", perturbed(ROWS, 0, "pos_rmse_m", "1.65e-06"))
    (c,) = diff.compare(a, b).changes
    assert (c.cell, c.column, c.kind, c.a, c.b) == (("circle", "reference", "default", "chapter"),
                                                   "pos_rmse_m", "number", "1.5e-06", "1.65e-06")
    assert c.abs_change == pytest.approx(0.15e-6, rel=1e-12)
    assert c.rel_change == pytest.approx(0.1, rel=1e-9)
    # fails when the relative change exceeds rel AND the absolute one exceeds abs
    assert diff.Gate(rel=0.05).fails(c) and not diff.Gate(rel=0.2).fails(c)
    assert diff.Gate(abs=1e-7).fails(c) and not diff.Gate(abs=1e-6).fails(c)
    assert not diff.Gate(rel=0.05, abs=1e-6).fails(c)  # the absolute change is small
    assert not diff.Gate(rel=0.2, abs=1e-9).fails(c)   # the relative change is small
    assert diff.Gate(rel=0.05, abs=1e-9).fails(c)
    assert not diff.Gate(timing=1.0).fails(c)          # timing alone does not gate numbers


def test_zero_nan_and_infinity_conventions(tmp_path):
    rows = perturbed(ROWS, 0, "pos_rmse_m", "0")
    a = write(tmp_path / "a", rows)
    rows_b = perturbed(rows, 0, "pos_rmse_m", "3e-12")
    rows_b = perturbed(rows_b, 1, "force_rmse_n", "nan")      # number -> NaN
    rows_b = perturbed(rows_b, 2, "steps", "inf")             # number -> inf
    b = write(tmp_path / "b", rows_b)                         # rhodonea force_rmse_n stays nan
    changes = {(c.cell[0], c.cell[1], c.column): c for c in diff.compare(a, b).changes}
    assert set(changes) == {("circle", "reference", "pos_rmse_m"), ("circle", "osqp", "force_rmse_n"),
                            ("rhodonea", "reference", "steps")}
    z = changes["circle", "reference", "pos_rmse_m"]
    assert z.rel_change == math.inf and z.abs_change == pytest.approx(3e-12)
    assert not diff.Gate(rel=1e-6, abs=1e-9).fails(z)          # 0 -> 3e-12 is within abs
    assert diff.Gate(rel=1e-6).fails(z)
    n = changes["circle", "osqp", "force_rmse_n"]
    assert math.isnan(n.abs_change) and n.rel_change == math.inf
    assert diff.Gate(rel=1.0, abs=1.0).fails(n)                 # NaN against a number always fails
    assert diff.describe(n) == "NaN on one side"
    i = changes["rhodonea", "reference", "steps"]
    assert i.abs_change == math.inf and diff.Gate(rel=1e6, abs=1e6).fails(i)


def test_timing_columns_are_ratios_and_only_slowdowns_fail(tmp_path):
    assert diff.is_timing("solve_us_median") and diff.is_timing("setup_us") and diff.is_timing("deadline_misses")
    assert not diff.is_timing("settle_time_s") and not diff.is_timing("steps") and not diff.is_timing("status")
    a = write(tmp_path / "a", ROWS)
    rows = perturbed(ROWS, 0, "solve_us_median", "3.2")    # 2.0 -> 3.2: x1.6
    rows = perturbed(rows, 1, "solve_us_median", "20.0")   # 40 -> 20: x0.5 (faster)
    rows = perturbed(rows, 0, "deadline_misses", "2")      # 0 -> 2: x inf
    b = write(tmp_path / "b", rows)
    d = diff.compare(a, b)
    by = {(c.cell[1], c.cell[0], c.column): c for c in d.changes}
    assert {c.kind for c in d.changes} == {"timing"}
    assert by["reference", "circle", "solve_us_median"].ratio == pytest.approx(1.6)
    assert by["osqp", "circle", "solve_us_median"].ratio == pytest.approx(0.5)
    assert by["reference", "circle", "deadline_misses"].ratio == math.inf
    assert sorted(d.timing["solve_us_median"]) == pytest.approx([0.5, 1.0, 1.6])
    g = diff.Gate(timing=1.5)
    assert [c.cell[1] + ":" + c.column for c in d.changes if g.fails(c)] == \
        ["reference:solve_us_median", "reference:deadline_misses"]
    assert not diff.Gate(timing=1.7).fails(by["reference", "circle", "solve_us_median"])
    assert not diff.Gate(rel=0, abs=0).fails(by["reference", "circle", "solve_us_median"])
    assert diff.timing_ratio(0.0, 0.0) == 1.0 and diff.timing_ratio(math.nan, math.nan) == 1.0
    assert math.isnan(diff.timing_ratio(math.nan, 2.0))
    text = diff.format_diff(d, g)
    assert "solve_us_median  ×1 [×0.5, ×1.6]" in text
    assert "timing cells past timing=1.5" in text and "×1.6" in text


def test_text_changes_fail_a_value_gate(tmp_path):
    a = write(tmp_path / "a", ROWS)
    b = write(tmp_path / "b", perturbed(ROWS, 2, "robot", "panda"))
    (c,) = diff.compare(a, b).changes
    assert (c.kind, c.column, c.a, c.b) == ("text", "robot", "iiwa-dh", "panda")
    assert diff.Gate(rel=1e9).fails(c) and diff.Gate(abs=1e9).fails(c) and not diff.Gate(timing=2).fails(c)
    # a column with text on one side and numbers on the other is compared as text
    b2 = write(tmp_path / "b2", perturbed(ROWS, 0, "steps", "n/a"))
    (t,) = diff.compare(a, b2).changes
    assert (t.kind, t.a, t.b) == ("text", "20000", "n/a")


def test_cells_and_columns_in_one_side_only(tmp_path):
    a = write(tmp_path / "a", ROWS)
    head_b = HEAD + ["objective"]
    rows_b = [r + ["min-norm"] for r in ROWS[:2]] + [["ur5e-circle", "ur5e", "reference", "default", "chapter",
                                                       "1", "1", "1", "1", "0", "min-norm"]]
    b = write(tmp_path / "b", rows_b, head_b)
    d = diff.compare(a, b)
    # objective is a key only when both sides have it; here it is a column of B only
    assert d.key == ("scenario", "solver", "profile", "adaptation")
    assert d.only_a == (("rhodonea", "reference", "default", "chapter"),)
    assert d.only_b == (("ur5e-circle", "reference", "default", "chapter"),)
    assert d.columns_only_b == ("objective",) and d.columns_only_a == ()
    assert d.changes == ()
    assert d.failures(diff.Gate(rel=0, abs=0)) == []
    fails = d.failures(diff.Gate(rel=0, abs=0), fail_on_missing=True)
    assert fails == ["rhodonea/reference/default/chapter: only in A", "ur5e-circle/reference/default/chapter: only in B",
                     "column objective: only in B"]
    text = diff.format_diff(d)
    assert "cells only in A (1):\n  rhodonea/reference/default/chapter" in text
    assert "columns only in B (1):\n  objective" in text
    assert main(["diff", str(a), str(b), "--fail-above", "rel=0"]) == 0
    assert main(["diff", str(a), str(b), "--fail-on-missing"]) == 1


def test_objective_is_a_key_when_both_have_it(tmp_path):
    head = HEAD + ["objective"]
    rows = [ROWS[0] + ["min-norm"], ROWS[0] + ["posture"]]
    a = write(tmp_path / "a", rows, head)
    b = write(tmp_path / "b", perturbed(rows, 1, "pos_rmse_m", "2e-06", head), head)
    d = diff.compare(a, b)
    assert d.key[-1] == "objective" and len(d.matched) == 2
    (c,) = d.changes
    assert c.cell == ("circle", "reference", "default", "chapter", "posture")


def test_table_lists_only_what_differs_with_a_count(tmp_path):
    a = write(tmp_path / "a", ROWS)
    rows = perturbed(ROWS, 0, "pos_rmse_m", "1.65e-06")
    rows = perturbed(rows, 1, "steps", "19000")
    b = write(tmp_path / "b", rows)
    d = diff.compare(a, b)
    text = diff.format_diff(d, diff.Gate(rel=0.06))
    assert "2 of 12 values differ, 0 of 6 timing values" in text
    lines = [ln for ln in text.splitlines() if ln.startswith("  circle/")]
    assert len(lines) == 2
    assert "pos_rmse_m" in lines[0] and "+10%" in lines[0] and lines[0].endswith("FAIL")
    assert "steps" in lines[1] and "-5%" in lines[1] and not lines[1].endswith("FAIL")
    assert "force_rmse_n" not in text
    # the limit keeps the table short
    short = diff.format_diff(d, limit=1)
    assert "… and 1 more (--all lists them)" in short


@pytest.mark.parametrize("spec, gate", [
    ("rel=1e-6,abs=1e-9,timing=1.5", diff.Gate(rel=1e-6, abs=1e-9, timing=1.5)),
    ("timing=2", diff.Gate(timing=2.0)),
    (" abs = 0 , rel=0 ", diff.Gate(rel=0.0, abs=0.0)),
])
def test_gate_syntax(spec, gate):
    assert diff.Gate.parse(spec) == gate
    assert diff.Gate.parse(str(gate)) == gate


@pytest.mark.parametrize("spec, words", [
    ("rel", "expected name=value"), ("speed=2", "expected name=value"), ("rel=x", "must be a number"),
    ("rel=-1", ">= 0"), ("timing=0", "> 0"), ("abs=nan", "finite"), ("rel=1,rel=2", "given twice"),
    ("", "no threshold"), (",", "no threshold"),
])
def test_gate_errors(spec, words):
    with pytest.raises(DiffError, match=words):
        diff.Gate.parse(spec)


def _one_line_error(capsys, argv, words):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("forceqp: error: ") and words in err, err


def test_cli_errors_are_one_line(tmp_path, capsys):
    a = write(tmp_path / "a", ROWS)
    _one_line_error(capsys, ["diff", str(a), str(tmp_path / "nope")], "does not exist")
    (tmp_path / "empty").mkdir()
    _one_line_error(capsys, ["diff", str(a), str(tmp_path / "empty")], "has no summary.csv")
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    _one_line_error(capsys, ["diff", str(a), str(tmp_path / "x.csv")], "not a forceqp summary")
    (tmp_path / "blank.csv").write_text("")
    _one_line_error(capsys, ["diff", str(a), str(tmp_path / "blank.csv")], "is empty")
    other = write(tmp_path / "other", [["x", "r", "s", "p", "l", "1", "1", "1", "1", "1"]])
    _one_line_error(capsys, ["diff", str(a), str(other)], "no cell in common")
    dup = write(tmp_path / "dup", [ROWS[0], ROWS[0]])
    _one_line_error(capsys, ["diff", str(dup), str(a)], "two rows for the cell circle/reference/default/chapter")
    ragged = tmp_path / "ragged.csv"
    ragged.write_text(",".join(HEAD) + "\n" + ",".join(ROWS[0][:-1]) + "\n")
    _one_line_error(capsys, ["diff", str(a), str(ragged)], "line 2: 9 fields")
    _one_line_error(capsys, ["diff", str(a), str(a), "--fail-above", "rtol=1"], "--fail-above")


def test_cli_gate_exit_codes(tmp_path, capsys):
    a = write(tmp_path / "a", ROWS)
    b = write(tmp_path / "b", perturbed(ROWS, 0, "force_rmse_n", "0.9500019"))  # rel 2e-6
    assert main(["diff", str(a), str(b)]) == 0                                   # no gate: report only
    out = capsys.readouterr().out
    assert "force_rmse_n" in out and "1 of 12 values differ" in out
    assert main(["diff", str(a), str(b), "--fail-above", "rel=1e-5"]) == 0
    assert "pass (rel=1e-05)" in capsys.readouterr().out
    assert main(["diff", str(a), str(b), "--fail-above", "rel=1e-6,abs=1e-9"]) == 1
    err = capsys.readouterr().err
    assert "FAIL: 1 past rel=1e-06,abs=1e-09" in err and "force_rmse_n: 0.95 -> 0.9500019" in err
    assert main(["diff", str(a / "summary.csv"), str(b / "summary.csv"), "--fail-above", "rel=1e-6,abs=1e-5"]) == 0
