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

from forceqp.bench import matrix as bench, metrics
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
        cols = [c for c in t1.columns if c not in ("solve_us", "step_us", "period_us")]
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
        cols = [c for c in t1.columns if c not in ("solve_us", "step_us", "period_us")]
        pd.testing.assert_frame_equal(t1[cols], t2[cols])


def test_bench_scheduler_that_cannot_be_reached_is_one_line_exit_2(tmp_path, capsys):
    code = main(["bench", "--scenarios", "fixed-points", "--solvers", "reference", "--duration", "0.1",
                 "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "scheduler" in err[0]
    assert not (tmp_path / "o").exists()


# -- the adaptation-law axis (issue #13) and the physics plant's columns (issue #12) ---------


def test_plan_crosses_the_laws_and_keeps_the_scenarios_own_law_unlabelled():
    from forceqp.errors import ForceQPError

    cells = bench.plan(["circle", "fixed-points"], ["reference"], ["default"], 0.1,
                       laws=["chapter", "rls", "normalized"])
    assert [(c.scenario, c.label) for c, _ in cells] == [
        ("circle", "reference"), ("circle", "reference+rls"), ("circle", "reference+normalized"),
        ("fixed-points", "reference"), ("fixed-points", "reference+rls"), ("fixed-points", "reference+normalized")]
    assert [sc.controller.adaptation for _, sc in cells[:3]] == ["chapter", "rls", "normalized"]
    assert len({bench.cell_fingerprint(c, sc) for c, sc in cells}) == 6
    with pytest.raises(ForceQPError, match="nosuch"):
        bench.plan(["circle"], ["reference"], ["default"], laws=["nosuch"])


def test_bench_with_laws_writes_one_cell_per_law(tmp_path, capsys):
    out = tmp_path / "laws"
    assert main(["bench", "--scenarios", "circle", "--solvers", "reference", "--laws", "chapter", "rls",
                 "--duration", "0.6", "--out", str(out), "--quiet", "--no-figures"]) == 0
    df = metrics.read_summary(out / "summary.csv")
    assert df["adaptation"].tolist() == ["chapter", "rls"] and set(df["solver"]) == {"reference"}
    assert (out / "circle" / "reference+rls" / "cell.json").is_file()
    assert not df.duplicated(["scenario", "solver", "adaptation"]).any()
    # the two laws give different estimates (rls identifies k_p within the run: 5000 N/m)
    assert df["kp_hat_final"].iloc[0] != df["kp_hat_final"].iloc[1]
    readme = (out / "README.md").read_text()
    assert "## Beyond the chapter: adaptation laws" in readme and "| circle | rls | reference |" in readme


def test_force_settle_after_contact_on_a_known_trace():
    t = np.arange(0, 2.0, 0.001)
    f = np.where(t < 0.25, 0.0, 20.0)
    f[(t >= 0.25) & (t < 0.6)] = 25.0        # outside the 1 N band until 0.6 s
    f[np.isclose(t, 0.7)] = 22.0             # one last excursion at 0.7 s
    tr = pd.DataFrame({"t": t, "force_true_n": f, "force_d_n": 20.0})
    assert bench.force_settle_after_contact(tr) == pytest.approx(0.701 - 0.25, abs=1e-9)
    assert np.isnan(bench.force_settle_after_contact(tr.assign(force_true_n=0.0)))


def test_physics_cell_summary_reads_the_measured_velocity(tmp_path):
    """On circle-mujoco the summary's velocity columns come from the measured θ̇ (trace columns
    qdot_norm, qdot_track_err), recomputed here with numpy; the trace's dtheta_* hold the command."""
    row = bench.run_cell(bench.Cell("circle-mujoco", "reference", duration=0.7), tmp_path)
    trace = pd.read_csv(tmp_path / "trace.csv")
    assert row["plant"] == "mujoco" and row["robot"] == "iiwa-dh"
    w = trace[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    assert row["peak_qdot_norm"] == pytest.approx(trace["qdot_norm"].max(), rel=1e-9)
    assert row["peak_qdot_norm"] != pytest.approx(np.sqrt((w * w).sum(axis=1)).max(), rel=1e-6)
    late = trace["t"] >= 0.1 - 1e-9
    assert row["qdot_track_err_max"] == pytest.approx(trace.loc[late, "qdot_track_err"].max(), rel=1e-9)
    assert row["qdot_track_err_max"] > 0
    f = trace["force_true_n"].to_numpy()
    k = int(np.argmax(f > 0))
    window = (trace["t"] >= trace["t"][k]) & (trace["t"] <= trace["t"][k] + 0.5 + 1e-9)
    assert row["impact_peak_n"] == pytest.approx(trace.loc[window, "force_true_n"].max(), rel=1e-9)
    assert row["max_velocity_violation_rad_s"] == pytest.approx(trace["velocity_violation"].max(), rel=1e-9)
