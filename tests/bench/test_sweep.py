"""``forceqp sweep`` (robustness issue): sampling, determinism across executors (local processes
vs a Dask cluster over TCP on loopback), resume, and tasks that raise or kill their worker."""

from __future__ import annotations

import math
import os

import numpy as np
import pandas as pd
import pytest

from forceqp import cli
from forceqp.bench import sweep
from forceqp.bench.metrics import SUMMARY_COLUMNS
from forceqp.scenario import load_scenario

SOLVERS = ["reference", "osqp"]
DURATION = 0.2


def numeric_equal(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Same rows: every column equal, numbers to 1e-12 (relative), timing columns aside."""
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    for c in a.columns:
        if c in sweep.TIMING_COLUMNS:
            continue
        x, y = a[c], b[c]
        if pd.api.types.is_numeric_dtype(x) and pd.api.types.is_numeric_dtype(y):
            np.testing.assert_allclose(x.to_numpy(float), y.to_numpy(float), rtol=1e-12,
                                       atol=1e-300, equal_nan=True, err_msg=c)
        else:
            assert x.fillna("").astype(str).tolist() == y.fillna("").astype(str).tolist(), c


def read(out) -> pd.DataFrame:
    df = pd.read_csv(out / "sweep.csv", keep_default_na=False, na_values=["nan", "NaN", ""])
    df["error"] = ["" if isinstance(v, float) and math.isnan(v) else str(v) for v in df["error"]]
    return df


# --------------------------------------------------------------------------------------
# sampling


def test_samples_are_in_their_ranges_and_independent_of_n(circle):
    sc = circle
    smp = sweep.draw_samples(sc, 400, seed=11)
    k = np.array([s.stiffness for s in smp])
    d = np.array([s.damping for s in smp])
    a = np.array([s.lengths for s in smp])
    th = np.array([s.theta0 for s in smp])
    sig = np.array([s.noise_std for s in smp])
    assert np.all((k >= 500) & (k <= 50_000)) and np.all((d >= 5) & (d <= 100))
    # log-uniform: log k is spread evenly (median near √(500·50000) = 5000)
    assert 3000 < np.median(k) < 8000
    assert np.all(np.abs(a - sc.robot.lengths) <= 0.03)
    assert np.all(np.abs(th - sc.robot.theta0) <= 0.1 + 1e-15)
    assert np.all((th >= sc.robot.theta_min) & (th <= sc.robot.theta_max))
    assert np.all((sig >= 0) & (sig <= 1))
    assert len({s.seed for s in smp}) == 400
    # sample i does not depend on N, and its own seed reproduces it
    assert sweep.draw_samples(sc, 3, seed=11) == smp[:3]
    assert sweep.sample_from_seed(sc, 7, smp[7].seed) == smp[7]
    assert sweep.draw_samples(sc, 3, seed=12)[0] != smp[0]


def test_clipped_theta0_inside_tight_limits(circle):
    sc = circle
    rb = sc.robot
    import dataclasses

    tight = dataclasses.replace(rb, theta_min=rb.theta0 - 0.01, theta_max=rb.theta0 + 0.01)
    sc2 = dataclasses.replace(sc, robot=tight)
    for s in sweep.draw_samples(sc2, 50, seed=0):
        th = np.array(s.theta0)
        assert np.all(th >= tight.theta_min) and np.all(th <= tight.theta_max)


def test_sample_applies_the_truth_only(circle):
    sc = circle
    s = sweep.draw_samples(sc, 1, seed=3)[0]
    sc2 = s.apply(sc)
    assert sc2.surface.stiffness == s.stiffness and sc2.surface.damping == s.damping
    np.testing.assert_array_equal(sc2.robot.lengths, s.lengths)
    np.testing.assert_array_equal(sc2.robot.theta0, s.theta0)
    assert sc2.faults.force_noise_std == s.noise_std and sc2.faults.seed == s.seed
    # the controller's initial estimates stay the scenario's
    assert sc2.surface.stiffness_estimate == sc.surface.stiffness_estimate
    np.testing.assert_array_equal(sc2.robot.lengths_estimate, sc.robot.lengths_estimate)


def test_wilson_interval():
    lo, hi = sweep.wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert sweep.wilson_interval(0, 2) == (0.0, pytest.approx(0.6576, abs=1e-4))
    lo, hi = sweep.wilson_interval(20, 20)
    assert hi == 1.0 and lo == pytest.approx(0.8389, abs=1e-4)


# --------------------------------------------------------------------------------------
# local vs Dask


def test_dask_cluster_gives_the_rows_of_the_local_executor(tmp_path, capsys):
    from distributed import LocalCluster

    local = tmp_path / "local"
    res = sweep.run_sweep("circle", 4, SOLVERS, local, duration=DURATION, seed=5, jobs=2)
    assert res.ran == 8 and res.reused == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        remote = tmp_path / "dask"
        code = cli.main(["sweep", "circle", "--samples", "4", "--solvers", *SOLVERS, "--duration",
                         str(DURATION), "--seed", "5", "--scheduler", addr, "--out", str(remote),
                         "--quiet"])
        assert code == 0, capsys.readouterr().err
    a, b = read(local), read(remote)
    assert list(a.columns) == sweep.sweep_columns()
    assert a[["sample", "solver"]].values.tolist() == [[i, s] for i in range(4) for s in sorted(SOLVERS)]
    assert (a["error"] == "").all() and (a["steps"] == round(DURATION / 0.001)).all()
    numeric_equal(a, b)
    ra = pd.read_csv(local / "robustness.csv")
    rb = pd.read_csv(remote / "robustness.csv")
    assert ra["solver"].tolist() == sorted(SOLVERS) and (ra["n"] == 4).all()
    keep = [c for c in ra.columns if not any(c.startswith(t) for t in sweep.TIMING_COLUMNS)]
    numeric_equal(ra[keep], rb[keep])


def test_sweep_columns_and_success_rule(tmp_path):
    res = sweep.run_sweep("circle", 2, ["reference", "pjmi"], tmp_path, duration=DURATION, seed=1,
                          jobs=1)
    df = res.sweep
    cols = list(df.columns)
    assert cols[:2] == ["sample", "seed"]
    assert cols[2:2 + len(sweep.SAMPLE_COLUMNS)] == list(sweep.SAMPLE_COLUMNS)
    assert [c for c in SUMMARY_COLUMNS if c in cols] == list(SUMMARY_COLUMNS)
    assert cols[-1] == "error"
    for _, r in df.iterrows():  # 0.2 s < settle_time: no steady state, RMSE NaN → no success
        assert math.isnan(r["force_rmse_n"]) and r["success"] == 0
    row = dict(df.iloc[0])
    row.update(force_rmse_n=0.5, pos_rmse_m=1e-3, max_angle_violation_rad=0.0,
               max_velocity_violation_rad_s=0.0, diverged=0, error="")
    assert sweep.is_success(row)
    for k, v in [("force_rmse_n", 1.0), ("pos_rmse_m", 2e-3), ("max_angle_violation_rad", 2e-6),
                 ("max_velocity_violation_rad_s", 2e-6), ("diverged", 1), ("error", "boom")]:
        assert not sweep.is_success({**row, k: v}), k
    rob = res.robustness
    assert rob["solver"].tolist() == ["pjmi", "reference"]
    for c in ("n", "successes", "success_rate", "success_ci_low", "success_ci_high",
              "mean_fallback_steps", "force_rmse_n_median", "force_rmse_n_worst"):
        assert c in rob.columns


# --------------------------------------------------------------------------------------
# resume and failures


def test_resume_skips_finished_tasks(tmp_path):
    first = sweep.run_sweep("circle", 3, SOLVERS, tmp_path, duration=DURATION, seed=2, jobs=2)
    assert first.ran == 6
    again = sweep.run_sweep("circle", 3, SOLVERS, tmp_path, duration=DURATION, seed=2, jobs=2)
    assert again.ran == 0 and again.reused == 6
    numeric_equal(first.sweep, again.sweep)
    # an interrupted sweep: one task file missing, final CSVs not written yet
    os.remove(tmp_path / "tasks" / "000001-osqp.json")
    os.remove(tmp_path / "sweep.csv")
    third = sweep.run_sweep("circle", 3, SOLVERS, tmp_path, duration=DURATION, seed=2, jobs=1)
    assert third.ran == 1 and third.reused == 5
    numeric_equal(first.sweep, read(tmp_path))
    # more samples: only the new ones run; samples 0-2 are unchanged
    more = sweep.run_sweep("circle", 4, SOLVERS, tmp_path, duration=DURATION, seed=2, jobs=2)
    assert more.ran == 2 and more.reused == 6
    numeric_equal(first.sweep, more.sweep.iloc[:6].reset_index(drop=True))
    # another seed or duration is another sweep: nothing reused
    other = sweep.run_sweep("circle", 1, SOLVERS, tmp_path, duration=DURATION, seed=3, jobs=1)
    assert other.ran == 2
    # a corrupt task file is run again, not trusted
    (tmp_path / "tasks" / "000000-osqp.json").write_text("{not json")
    fixed = sweep.run_sweep("circle", 1, SOLVERS, tmp_path, duration=DURATION, seed=3, jobs=1)
    assert fixed.ran == 1
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]


def faulty_task(task: sweep.SweepTask) -> dict:
    """Sample 1 × reference kills its worker process; sample 2 × osqp raises."""
    if task.sample.index == 1 and task.solver == "reference":
        os._exit(7)
    if task.sample.index == 2 and task.solver == "osqp":
        raise RuntimeError("boom in the worker")
    return sweep.run_task(task)


def test_a_task_that_raises_or_kills_its_worker_becomes_an_error_row(tmp_path):
    clean = sweep.run_sweep("circle", 4, SOLVERS, tmp_path / "clean", duration=DURATION, seed=4,
                            jobs=2)
    res = sweep.run_sweep("circle", 4, SOLVERS, tmp_path / "faulty", duration=DURATION, seed=4,
                          jobs=2, task_fn=faulty_task)
    df = read(tmp_path / "faulty")
    assert len(df) == 8
    err = dict(zip(zip(df["sample"], df["solver"]), df["error"].fillna("")))
    assert "BrokenProcessPool" in err[(1, "reference")]
    assert "RuntimeError: boom in the worker" in err[(2, "osqp")]
    assert sum(bool(v) for v in err.values()) == 2
    bad = df["error"].fillna("") != ""
    assert (df.loc[bad, "success"] == 0).all()
    assert df.loc[bad, "force_rmse_n"].isna().all()
    # every other row is the clean run's row, and the error rows keep the sampled values
    c = clean.sweep
    numeric_equal(df[~bad].reset_index(drop=True), c[~bad.to_numpy()].reset_index(drop=True))
    numeric_equal(df.loc[bad, ["sample", "seed", *sweep.SAMPLE_COLUMNS]].reset_index(drop=True),
                  c.loc[bad.to_numpy(), ["sample", "seed", *sweep.SAMPLE_COLUMNS]].reset_index(drop=True))
    rob = pd.read_csv(tmp_path / "faulty" / "robustness.csv")
    assert rob.set_index("solver").loc["reference", "errors"] == 1
    assert rob.set_index("solver").loc["osqp", "errors"] == 1
    assert res.ran == 8


# --------------------------------------------------------------------------------------
# any arm (issue #11)


def test_a_urdf_arm_is_sampled_by_relative_spread_with_its_own_joint_count():
    sc = load_scenario("ur5e-circle")
    p0, n, n_params = sc.robot.lengths, sc.robot.n, len(sc.robot.lengths)
    assert n == 6 and n_params > 4
    samples = sweep.draw_samples(sc, 40, seed=2)
    rel = np.array([np.asarray(s.lengths) / p0 - 1.0 for s in samples])
    # p_i⁰(1 + U[−0.08, 0.08]): every component keeps its URDF sign, spread fills the band
    assert np.all(np.abs(rel) <= 0.08) and np.abs(rel).max() > 0.07
    assert all(len(s.theta0) == 6 for s in samples)
    d = np.array([np.asarray(s.theta0) - sc.robot.theta0 for s in samples])
    assert np.all(np.abs(d) <= 0.1 + 1e-15) and np.abs(d).max() > 0.09
    # the chapter's arm keeps its ±3 cm absolute spread on 4 lengths
    ch = load_scenario("circle")
    a = np.array([np.asarray(s.lengths) - ch.robot.lengths for s in sweep.draw_samples(ch, 40, seed=2)])
    assert a.shape == (40, 4) and np.all(np.abs(a) <= 0.03) and np.abs(a).max() > 0.028


def test_sweep_on_a_six_joint_arm_writes_its_columns(tmp_path):
    sc = load_scenario("ur5e-circle")
    n_params = len(sc.robot.lengths)
    res = sweep.run_sweep("ur5e-circle", 1, ["reference"], tmp_path, duration=0.05, seed=0, jobs=1)
    cols = list(read(tmp_path).columns)
    assert "theta0_6" in cols and "theta0_7" not in cols
    assert f"length_{n_params}_true" in cols and f"length_{n_params + 1}_true" not in cols
    row = res.sweep.iloc[0]
    assert row["error"] == "" and row["robot"] == "ur5e" and row["steps"] == 50
    smp = sweep.draw_samples(sc, 1, seed=0)[0]
    assert [row[f"theta0_{j}"] for j in range(1, 7)] == pytest.approx(list(smp.theta0), rel=1e-15)


def test_sweep_with_laws_runs_each_sample_with_each_law(tmp_path):
    res = sweep.run_sweep("circle", 2, ["reference"], tmp_path, duration=0.3, seed=3, jobs=1,
                          laws=["chapter", "rls"])
    df = read(tmp_path)
    assert df[["sample", "adaptation"]].values.tolist() == [[0, "chapter"], [0, "rls"], [1, "chapter"], [1, "rls"]]
    # the same sampled truth for both laws of a sample, different estimates
    for i in (0, 1):
        g = df[df["sample"] == i]
        assert g["stiffness_true"].nunique() == 1 and g["kp_hat_final"].nunique() == 2
    rob = res.robustness
    assert rob[["solver", "adaptation"]].values.tolist() == [["reference", "chapter"], ["reference", "rls"]]
    assert (rob["n"] == 2).all()
    reading = (tmp_path / "READING.md").read_text()
    assert "| reference+chapter |" in reading and "| reference+rls |" in reading
    with pytest.raises(Exception, match="nosuch"):
        sweep.run_sweep("circle", 1, ["reference"], tmp_path / "b", duration=0.1, laws=["nosuch"])
