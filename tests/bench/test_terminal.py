"""`forceqp bench` ends with a compact table of the summary and the path of its README."""

from pathlib import Path

import pandas as pd

from forceqp import cli


def test_bench_prints_the_table_and_the_report_path(tmp_path, capsys):
    out = tmp_path / "b"
    argv = ["bench", "--scenarios", "circle", "--solvers", "reference", "pjmi", "--duration", "2.5",
            "--out", str(out), "--no-figures"]
    assert cli.main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert Path(lines[-1]) == out / "README.md" and Path(lines[-1]).is_file()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("scenario"))
    assert lines[head].split() == ["scenario", "backend", "pos", "RMSE", "mm", "force", "RMSE", "N",
                                   "violations", "solve", "µs", "med", "solve", "µs", "p99", "fallbacks"]
    summary = pd.read_csv(out / "summary.csv")
    for i, solver in enumerate(("reference", "pjmi")):
        cells = lines[head + 2 + i].split()
        row = summary[summary.solver == solver].iloc[0]
        assert cells[:2] == ["circle", solver]
        assert float(cells[2]) == float(f"{row.pos_rmse_m * 1e3:.3g}")
        assert float(cells[3]) == float(f"{row.force_rmse_n:.3g}")
        assert int(cells[4]) == row.violation_steps
        assert float(cells[5]) == float(f"{row.solve_us_median:.3g}")
        assert float(cells[6]) == float(f"{row.solve_us_p99:.3g}")
        assert int(cells[7]) == row.fallback_steps
    # --quiet prints the path alone (the cells are reused)
    assert cli.main(argv + ["--quiet"]) == 0
    assert capsys.readouterr().out.strip().splitlines() == [str(out / "README.md")]


def test_the_law_shows_only_when_the_rows_ran_several():
    from forceqp.bench.terminal import result_table

    row = {"scenario": "circle", "solver": "reference", "profile": "default", "adaptation": "chapter",
           "pos_rmse_m": 1e-6, "force_rmse_n": 0.9, "violation_steps": 0, "solve_us_median": 3.0,
           "solve_us_p99": 9.0, "fallback_steps": 0}
    one = result_table([row])
    assert "[chapter]" not in one
    two = result_table([row, dict(row, adaptation="rls", force_rmse_n=0.01)])
    body = two.splitlines()[2:]
    assert body[0].split()[:3] == ["circle", "reference", "[chapter]"]
    assert body[1].split()[:3] == ["circle", "reference", "[rls]"]
