"""The bench runner: resume after a kill, --rerun, changed arguments, --jobs, progress output."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from forceqp import bench, metrics
from forceqp.cli import main

CONTROL_COLUMNS = ["pos_err_max_m", "settle_time_s", "max_angle_violation_rad", "violation_steps",
                   "infeasible_steps", "fallback_steps", "failures", "sol_err_max", "peak_qdot_norm",
                   "kp_hat_final", "lengths_err_final_m"]


def _done_cells(out: Path) -> list[Path]:
    return sorted(p.parent for p in out.glob("*/*/summary.csv"))


def test_killed_bench_resumes_without_duplicates(tmp_path):
    out = tmp_path / "res"
    argv = [sys.executable, "-m", "forceqp", "bench", "--scenarios", "fixed-point-pjmi-neg", "fixed-points",
            "--solvers", "reference", "rnn", "--duration", "2.5", "--out", str(out), "--quiet", "--no-figures"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 240
    try:
        while not _done_cells(out):
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            assert time.monotonic() < deadline
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    done_at_kill = _done_cells(out)
    assert 1 <= len(done_at_kill) < 4, "the kill must land mid-matrix"
    assert not (out / "summary.csv").exists()
    first = done_at_kill[0]
    first_cell = (first / "cell.json").read_text()
    # a cell killed mid-way has no summary.csv: it is not done
    res = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    df = pd.read_csv(out / "summary.csv")
    assert len(df) == 4 and not df.duplicated(["scenario", "solver", "profile"]).any()
    assert (first / "cell.json").read_text() == first_cell, "a finished cell was rerun"
    assert len(_done_cells(out)) == 4
    for cdir in _done_cells(out):
        assert not list(cdir.glob(".*.tmp"))
        assert len(pd.read_csv(cdir / "trace.csv")) == 2500
    assert not list(out.glob(".*.tmp"))


def test_resume_rerun_and_changed_arguments(tmp_path, capsys):
    out = tmp_path / "res"
    args = ["bench", "--scenarios", "fixed-points", "--solvers", "reference", "pjmi", "--duration", "0.2",
            "--out", str(out), "--no-figures"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "[1/2]" in err and "[2/2]" in err              # one progress line per finished cell
    cell = out / "fixed-points" / "reference" / "cell.json"
    stamp = cell.read_text()
    res = bench.run_bench(["fixed-points"], ["reference", "pjmi"], duration=0.2, out=out, quiet=True, figures=False)
    assert (res.ran, res.skipped) == (0, 2) and len(res.rows) == 2
    assert cell.read_text() == stamp
    res = bench.run_bench(["fixed-points"], ["reference", "pjmi"], duration=0.2, out=out, quiet=True,
                          figures=False, rerun=True)
    assert (res.ran, res.skipped) == (2, 0)
    assert json.loads(cell.read_text())["wall_s"] != json.loads(stamp)["wall_s"]
    # another duration is another result: the cells rerun, and the table holds the new rows only
    res = bench.run_bench(["fixed-points"], ["reference", "pjmi"], duration=0.25, out=out, quiet=True, figures=False)
    assert res.ran == 2
    df = pd.read_csv(out / "summary.csv")
    assert len(df) == 2 and (df["steps"] == 250).all()
    # a smaller matrix in the same folder: summary.csv lists exactly the cells asked for
    assert main(["bench", "--scenarios", "fixed-points", "--solvers", "pjmi", "--duration", "0.25",
                 "--out", str(out), "--no-figures", "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    df = pd.read_csv(out / "summary.csv")
    assert list(df["solver"]) == ["pjmi"]


def test_parallel_jobs_give_the_same_rows(tmp_path):
    scen, solvers = ["fixed-point-pjmi-neg", "circle"], ["reference", "pjmi"]
    r1 = bench.run_bench(scen, solvers, duration=0.3, out=tmp_path / "j1", jobs=1, quiet=True, figures=False)
    r2 = bench.run_bench(scen, solvers, duration=0.3, out=tmp_path / "j2", jobs=2, quiet=True, figures=False)
    assert r1.failed == [] and r2.failed == []
    a = metrics.read_summary(tmp_path / "j1" / "summary.csv")
    b = metrics.read_summary(tmp_path / "j2" / "summary.csv")
    assert list(a["scenario"] + a["solver"]) == list(b["scenario"] + b["solver"])  # matrix order, not finish order
    pd.testing.assert_frame_equal(a[CONTROL_COLUMNS], b[CONTROL_COLUMNS])
    for cdir in _done_cells(tmp_path / "j2"):
        t1 = pd.read_csv(tmp_path / "j1" / cdir.relative_to(tmp_path / "j2") / "trace.csv")
        t2 = pd.read_csv(cdir / "trace.csv")
        cols = [c for c in t1.columns if c not in ("solve_us", "step_us")]
        pd.testing.assert_frame_equal(t1[cols], t2[cols])


def test_steady_state_metrics_match_a_direct_computation_from_the_trace(tmp_path):
    """pos/force RMSE and max over t >= settle_time, recomputed with numpy from trace.csv."""
    from forceqp.scenario import load_scenario

    out = tmp_path / "run"
    assert main(["run", "circle", "--solver", "reference", "--duration", "2.5", "--no-figures",
                 "--out", str(out)]) == 0
    sc = load_scenario("circle")
    trace = pd.read_csv(out / "trace.csv")
    row = pd.read_csv(out / "summary.csv").iloc[0]
    ss = trace["t"].to_numpy() >= sc.settle_time - 1e-9
    assert 0 < ss.sum() < len(trace)
    n = np.asarray(sc.surface.normal, float)
    n = n / np.linalg.norm(n)
    e = trace[["x", "y", "z"]].to_numpy() - trace[["x_d", "y_d", "z_d"]].to_numpy()
    e_t = np.linalg.norm(e - np.outer(e @ n, n), axis=1)[ss]
    f = (trace["force_true_n"] - trace["force_d_n"]).to_numpy()[ss]
    ori = trace["ori_err_rad"].to_numpy()[ss]
    expect = {"pos_rmse_m": np.sqrt(np.mean(e_t ** 2)), "pos_err_max_m": e_t.max(),
              "force_rmse_n": np.sqrt(np.mean(f ** 2)), "force_err_max_n": np.abs(f).max(),
              "ori_rmse_rad": np.sqrt(np.mean(ori ** 2))}
    for c, v in expect.items():
        assert row[c] == pytest.approx(v, rel=1e-8), c


def test_bench_on_a_dask_scheduler_gives_the_rows_of_the_local_run(tmp_path, capsys):
    from distributed import LocalCluster

    scen, solvers = ["fixed-points"], ["reference", "pjmi"]
    bench.run_bench(scen, solvers, duration=0.3, out=tmp_path / "local", quiet=True, figures=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        code = main(["bench", "--scenarios", *scen, "--solvers", *solvers, "--duration", "0.3",
                     "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "dask"),
                     "--quiet", "--no-figures"])
        assert code == 0, capsys.readouterr().err
    a = metrics.read_summary(tmp_path / "local" / "summary.csv")
    b = metrics.read_summary(tmp_path / "dask" / "summary.csv")
    assert list(a["solver"]) == solvers == list(b["solver"])
    pd.testing.assert_frame_equal(a[CONTROL_COLUMNS], b[CONTROL_COLUMNS])
    for s in solvers:
        t1 = pd.read_csv(tmp_path / "local" / "fixed-points" / s / "trace.csv")
        t2 = pd.read_csv(tmp_path / "dask" / "fixed-points" / s / "trace.csv")
        cols = [c for c in t1.columns if c not in ("solve_us", "step_us")]
        pd.testing.assert_frame_equal(t1[cols], t2[cols])


def test_bench_scheduler_that_cannot_be_reached_is_one_line_exit_2(tmp_path, capsys):
    code = main(["bench", "--scenarios", "fixed-points", "--solvers", "reference", "--duration", "0.1",
                 "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "scheduler" in err[0]
    assert not (tmp_path / "o").exists()
