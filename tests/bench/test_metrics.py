"""Unit tests of forceqp.bench.metrics (summary definitions) and forceqp.bench.io (CSV, atomic writes) on
synthetic traces with known answers."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from forceqp.bench import io as fio
from forceqp.bench import metrics
from forceqp.loop.recorder import COLUMNS

DT = 0.001


def synthetic_trace(T: float = 10.0, dt: float = DT) -> pd.DataFrame:
    n = int(round(T / dt))
    df = pd.DataFrame(np.zeros((n, len(COLUMNS))), columns=list(COLUMNS))
    df["t"] = np.arange(n) * dt
    df["status"] = "optimal"
    df["fallback"] = 0
    df["adapt_skipped"] = 0
    df["kp_hat"] = 5000.0
    df["kd_hat"] = 20.0
    for i, a in enumerate([0.36, 0.42, 0.40, 0.26], start=1):
        df[f"a_hat_{i}"] = a
    return df


def info(segment_starts=(0.0,), settle=2.0, normal=(0.0, 0.0, 1.0), T=10.0) -> dict:
    return {"name": "syn", "task": "pose", "dt": DT, "duration": T, "settle_time": settle,
            "segment_starts": list(segment_starts), "normal": list(normal),
            "lengths": [0.36, 0.42, 0.40, 0.26],
            "theta_min": [-2.0] * 7, "theta_max": [2.0] * 7,
            "dtheta_min": [-2.0] * 7, "dtheta_max": [2.0] * 7}


def test_tangential_error_ignores_the_normal_component():
    df = synthetic_trace(1.0)
    df["x"], df["y"], df["z"] = 0.003, 0.004, 0.5   # normal (z) offset must not count
    e = metrics.tangential_error(df, [0.0, 0.0, 1.0])
    assert np.allclose(e, 0.005)
    # a tilted normal: n = (1, 0, 0) leaves y and z
    e2 = metrics.tangential_error(df, [2.0, 0.0, 0.0])
    assert np.allclose(e2, math.hypot(0.004, 0.5))


def test_known_rmse_over_steady_state_only():
    df = synthetic_trace(10.0)
    t = df["t"].to_numpy()
    # transient: 1 m error before t = 2 (excluded); afterwards a sine of amplitude 2 mm in x
    df["x"] = np.where(t < 2.0, 1.0, 0.002 * np.sin(2 * np.pi * t))
    df["ori_err_rad"] = np.where(t < 2.0, 5.0, 0.01)
    df["force_true_n"] = np.where(t < 2.0, 100.0, 21.0)
    df["force_d_n"] = 20.0
    row = metrics.summarize(df, info(), solver="s", profile="default")
    assert row["pos_rmse_m"] == pytest.approx(0.002 / math.sqrt(2), rel=1e-3)
    assert row["pos_err_max_m"] == pytest.approx(0.002, rel=1e-6)
    assert row["ori_rmse_rad"] == pytest.approx(0.01)
    assert row["force_rmse_n"] == pytest.approx(1.0)
    assert row["force_err_max_n"] == pytest.approx(1.0)
    assert tuple(row) == metrics.SUMMARY_COLUMNS


def test_steady_state_mask_with_a_target_switch():
    t = np.arange(10000) * DT
    mask = metrics.steady_state_mask(t, [0.0, 5.0], 2.0)
    expected = ((t >= 2.0) & (t < 5.0)) | (t >= 7.0)
    assert np.array_equal(mask, expected)
    # a short run has no steady state: NaN metrics, not an error
    df = synthetic_trace(0.3)
    row = metrics.summarize(df, info(), solver="s", profile="default")
    assert math.isnan(row["pos_rmse_m"]) and math.isnan(row["force_rmse_n"])


def test_settle_time_per_segment_takes_the_longest():
    df = synthetic_trace(10.0)
    t = df["t"].to_numpy()
    tau1, tau2, e0 = 0.1, 0.2, 0.2
    seg2 = t >= 5.0
    err = np.where(seg2, e0 * np.exp(-(t - 5.0) / tau2), e0 * np.exp(-t / tau1))
    df["x"] = err
    # exact discrete answer: the first sample after the last one above 5 mm
    s1 = t[~seg2][np.nonzero(err[~seg2] > 0.005)[0][-1] + 1]
    s2 = t[seg2][np.nonzero(err[seg2] > 0.005)[0][-1] + 1] - 5.0
    assert s1 == pytest.approx(tau1 * math.log(e0 / 0.005), abs=2 * DT)
    assert s2 == pytest.approx(tau2 * math.log(e0 / 0.005), abs=2 * DT)
    row = metrics.summarize(df, info([0.0, 5.0]), solver="s", profile="default")
    assert row["settle_time_s"] == pytest.approx(max(s1, s2), abs=1e-9)
    # a segment that never stays inside the band → NaN; no excursion at all → 0
    assert math.isnan(metrics.settle_time(t, np.where(t > 9.0, 1.0, 0.0), [0.0, 5.0]))
    assert metrics.settle_time(t, np.zeros_like(t), [0.0, 5.0]) == 0.0
    # re-entering the band after leaving it again counts from the last exit
    bump = np.where((t > 1.0) & (t < 1.5), 0.01, 0.0)
    assert metrics.settle_time(t, bump, [0.0]) == pytest.approx(1.5, abs=2 * DT)


def test_constraint_counts_timing_and_estimates():
    df = synthetic_trace(1.0)
    n = len(df)
    df.loc[10:19, "status"] = "infeasible"
    df.loc[10:19, "fallback"] = 1
    df.loc[30:34, "status"] = "inaccurate"
    df.loc[40:42, "angle_violation"] = 0.5
    df.loc[50, "velocity_violation"] = 1e-7          # below the 1e-6 tolerance: not counted
    df.loc[51, "velocity_violation"] = 2e-6
    df["solve_us"] = np.arange(n, dtype=float)
    df["step_us"] = 10.0
    df.loc[[5, 6], "step_us"] = 1500.0
    df.loc[7, "dtheta_1"], df.loc[7, "dtheta_2"] = 3.0, 4.0
    df.loc[n - 1, "a_hat_2"] = 0.45
    df.loc[n - 1, "kp_hat"] = 4800.0
    df["eq_residual"] = 1e-9
    acc = {"sol_err": np.full(n, 1e-3), "obj_gap": np.full(n, 2e-4)}
    row = metrics.summarize(df, info(), solver="s", profile="high", accuracy=acc, setup_us=12.5)
    assert row["infeasible_steps"] == 10 and row["fallback_steps"] == 10
    assert row["failures"] == 15
    assert row["violation_steps"] == 4
    assert row["max_angle_violation_rad"] == 0.5
    assert row["max_velocity_violation_rad_s"] == pytest.approx(2e-6)
    assert row["deadline_misses"] == 2
    assert row["solve_us_median"] == pytest.approx(np.median(np.arange(n)))
    assert row["solve_us_max"] == n - 1
    assert row["peak_qdot_norm"] == pytest.approx(5.0)
    assert row["lengths_err_final_m"] == pytest.approx(0.03)
    assert row["kp_hat_final"] == 4800.0 and row["kd_hat_final"] == 20.0
    assert row["sol_err_median"] == pytest.approx(1e-3) and row["obj_gap_median"] == pytest.approx(2e-4)
    assert row["setup_us"] == 12.5 and row["profile"] == "high"
    frame = metrics.summary_frame([row])
    for c, d in metrics.SUMMARY_DTYPES.items():
        assert (frame[c].dtype == object or pd.api.types.is_string_dtype(frame[c])) if d == "str" \
            else str(frame[c].dtype) == d


def test_regressor_error_vanishes_for_true_lengths_and_is_quadratic_in_the_offset():
    rng = np.random.default_rng(0)
    df = synthetic_trace(0.02)
    for i in range(1, 8):
        df[f"theta_{i}"] = rng.uniform(-1, 1, len(df))
        df[f"dtheta_{i}"] = rng.uniform(-1, 1, len(df))
    lengths = [0.36, 0.42, 0.40, 0.26]
    e0 = metrics.regressor_error(df, lengths)
    assert np.max(e0) < 1e-28
    df["a_hat_2"] = 0.42 + 0.01
    e1 = metrics.regressor_error(df, lengths)
    df["a_hat_2"] = 0.42 + 0.02
    e2 = metrics.regressor_error(df, lengths)
    assert e1[0] == 0.0                    # ω_{−1} = 0: nothing sensed at step 0
    assert np.allclose(e2[1:], 4 * e1[1:], rtol=1e-9)
    assert np.all(e1[1:] > 0)


def test_fast_csv_round_trips_the_trace(tmp_path):
    df = synthetic_trace(0.5)
    rng = np.random.default_rng(1)
    df["x"] = rng.normal(size=len(df))
    df.loc[3, "y"] = np.nan
    df.loc[4, "z"] = np.inf
    df.loc[5, "status"] = "infeasible"
    df.loc[6, "fallback"] = 1
    path = tmp_path / "trace.csv"
    fio.write_csv(path, df)
    back = pd.read_csv(path)
    assert list(back.columns) == list(COLUMNS)
    assert np.allclose(back["x"], df["x"], rtol=1e-11, atol=0)
    assert np.isnan(back.loc[3, "y"]) and back.loc[4, "z"] == np.inf
    assert back.loc[5, "status"] == "infeasible" and back["fallback"].dtype == np.int64
    assert not list(tmp_path.glob(".*.tmp"))


def test_summary_csv_floats_stay_floats(tmp_path):
    df = synthetic_trace(0.3)
    row = metrics.summarize(df, info(), solver="s", profile="default")
    fio.write_csv(tmp_path / "s.csv", metrics.summary_frame([row]), float_format="%r")
    back = pd.read_csv(tmp_path / "s.csv")
    for c, d in metrics.SUMMARY_DTYPES.items():
        assert (back[c].dtype == object or pd.api.types.is_string_dtype(back[c])) if d == "str" \
            else str(back[c].dtype) == d, c


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path, monkeypatch):
    p = tmp_path / "f.txt"
    fio.atomic_write_text(p, "old")

    def failing_replace(src, dst):
        raise OSError(28, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(fio.os, "replace", failing_replace)
        with pytest.raises(fio.OutputError):
            fio.atomic_write_text(p, "new content")
    assert p.read_text() == "old"
    with pytest.raises(fio.OutputError):
        fio.atomic_write_text(tmp_path / "missing" / "f.txt", "x")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(fio.OutputError):
        fio.check_writable_target(tmp_path / "afile" / "out")
    assert not list(tmp_path.glob(".*.tmp"))


# -- any arm (issue #11): n and n_params from the trace's own columns -------------------------


def _arm_trace(n: int, n_params: int, steps: int, seed: int = 3) -> pd.DataFrame:
    from forceqp.loop.recorder import columns

    rng = np.random.default_rng(seed)
    df = pd.DataFrame(np.zeros((steps, len(columns(n, n_params)))), columns=list(columns(n, n_params)))
    df["t"] = np.arange(steps) * DT
    df["status"] = "optimal"
    for i in range(1, n + 1):
        df[f"theta_{i}"] = rng.uniform(-1, 1, steps)
        df[f"dtheta_{i}"] = rng.uniform(-1, 1, steps)
    return df


def test_summary_of_a_six_joint_trace_reads_its_own_columns():
    n, n_params = 6, 9
    df = _arm_trace(n, n_params, 50)
    p_true = np.linspace(0.1, 0.5, n_params)
    for i in range(n_params):
        df[f"a_hat_{i + 1}"] = p_true[i] + (0.003 if i == 7 else 0.0)
    inf = dict(info(T=0.05), robot="ur5e", lengths=list(p_true),
               theta_min=[-3.0] * n, theta_max=[3.0] * n, dtheta_min=[-3.0] * n, dtheta_max=[3.0] * n)
    row = metrics.summarize(df, inf, solver="s", profile="default")
    w = df[[f"dtheta_{i}" for i in range(1, 7)]].to_numpy()
    assert row["robot"] == "ur5e"
    assert row["peak_qdot_norm"] == pytest.approx(np.sqrt((w * w).sum(axis=1)).max(), rel=1e-12)
    assert row["lengths_err_final_m"] == pytest.approx(0.003, rel=1e-9)
    assert metrics.trace_dims(df) == (6, 9)
    # a true parameter vector of the wrong size is an error, not a broadcast or a silent number
    with pytest.raises(ValueError, match="learnable parameters"):
        metrics.summarize(df, dict(inf, lengths=list(p_true[:4])), solver="s", profile="default")


def test_limit_excursions_cover_every_joint_of_a_six_joint_arm():
    df = _arm_trace(6, 3, 20)
    df["theta_6"] = 0.0
    df.loc[5:7, "theta_6"] = 2.5
    exc = metrics.limit_excursions(df, [-2.0] * 6, [2.0] * 6)
    assert [e["joint"] for e in exc] == [6] and exc[0]["max_excess"] == pytest.approx(0.5)


def test_regressor_error_on_a_urdf_arm_matches_finite_differences_of_the_tool_position():
    """‖Y(θ_k, ω_{k−1})(p̂_k − p)‖² against d/dh [x(θ + hω, p̂) − x(θ + hω, p)] (central
    differences of the robot model's position: an oracle that never touches the regressor)."""
    from forceqp.scenario.build import params_estimate, robot_model, true_params
    from forceqp.scenario import load_scenario

    sc = load_scenario("ur5e-circle")
    robot = robot_model(sc)
    p, p_hat = true_params(sc), params_estimate(sc)
    df = _arm_trace(robot.n, robot.n_params, 6)
    for i in range(robot.n_params):
        df[f"a_hat_{i + 1}"] = p_hat[i]
    e = metrics.regressor_error(df, p, robot)
    theta = df[[f"theta_{i}" for i in range(1, robot.n + 1)]].to_numpy()
    omega = df[[f"dtheta_{i}" for i in range(1, robot.n + 1)]].to_numpy()
    h = 1e-6
    assert e[0] == 0.0
    for k in range(1, len(df)):
        def gap(s):
            return robot.pose(theta[k] + s * omega[k - 1], p_hat).position - robot.pose(theta[k] + s * omega[k - 1], p).position
        d = (gap(h) - gap(-h)) / (2 * h)
        assert e[k] == pytest.approx(float(d @ d), rel=1e-5)
    assert np.all(e[1:] > 1e-8)
    # the D-H default on a URDF trace is refused with the counts, never a broadcast error
    with pytest.raises(ValueError, match="6 joints"):
        metrics.regressor_error(df, p)


# -- physics plant columns (issue #12) -------------------------------------------------------


def _contact_trace() -> pd.DataFrame:
    df = synthetic_trace(2.0)
    t = df["t"].to_numpy()
    # first contact at t = 0.3 s; a 90 N spike at 0.55 s (inside the 0.5 s window), 150 N at
    # 0.81 s (outside it), 20 N otherwise
    f = np.where(t < 0.3 - 1e-12, 0.0, 20.0)
    f[np.isclose(t, 0.55)] = 90.0
    f[np.isclose(t, 0.81)] = 150.0
    df["force_true_n"] = f
    df["force_d_n"] = 20.0
    rng = np.random.default_rng(5)
    for i in range(1, 8):
        df[f"dtheta_{i}"] = rng.uniform(-0.1, 0.1, len(df))
    df["qdot_norm"] = 0.5
    df.loc[1000, "qdot_norm"] = 3.0          # the measured speed's peak, above every command's
    df["qdot_track_err"] = 1e-4
    df.loc[50, "qdot_track_err"] = 0.7       # t = 0.05 s: inside the skipped 0.1 s
    df.loc[1500, "qdot_track_err"] = 2e-3
    return df


def test_impact_peak_is_the_largest_true_force_in_the_half_second_after_first_contact():
    row = metrics.summarize(_contact_trace(), info(T=2.0), solver="s", profile="default")
    assert row["impact_peak_n"] == 90.0
    never = synthetic_trace(1.0)
    assert math.isnan(metrics.summarize(never, info(T=1.0), solver="s", profile="default")["impact_peak_n"])


def test_velocity_columns_read_the_measured_speed_on_the_physics_plant_only():
    df = _contact_trace()
    w = df[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    kin = metrics.summarize(df, dict(info(T=2.0), plant="kinematic"), solver="s", profile="default")
    phy = metrics.summarize(df, dict(info(T=2.0), plant="mujoco"), solver="s", profile="default")
    assert kin["peak_qdot_norm"] == pytest.approx(np.sqrt((w * w).sum(axis=1)).max(), rel=1e-12)
    assert phy["peak_qdot_norm"] == 3.0 and phy["plant"] == "mujoco" and kin["plant"] == "kinematic"
    # after the first 0.1 s only
    assert kin["qdot_track_err_max"] == phy["qdot_track_err_max"] == 2e-3
    assert math.isnan(metrics.summarize(synthetic_trace(0.5).drop(columns=["qdot_track_err"]), info(T=0.5),
                                        solver="s", profile="default")["qdot_track_err_max"])


def test_a_summary_written_before_the_later_columns_reads(tmp_path):
    """A summary.csv without the columns added later (objective, period_us_median, the
    objectives' and contact's numbers) reads: the objective as the chapter's, numbers NaN."""
    from forceqp.bench.metrics import SUMMARY_COLUMNS, read_summary

    later = {"objective", "period_us_median", "normal_err_rmse_deg", "accel_max_rad_s2",
             "accel_violation_rad_s2", "kinetic_energy_js", "joint_drift_rad", "manipulability_min"}
    cols = [c for c in SUMMARY_COLUMNS if c not in later]
    row = {c: ("x" if c in ("scenario", "robot", "plant", "solver", "profile", "adaptation", "task")
               else 1) for c in cols}
    path = tmp_path / "summary.csv"
    path.write_text(",".join(cols) + "\n" + ",".join(str(row[c]) for c in cols) + "\n")
    df = read_summary(path)
    assert list(df.columns) == list(SUMMARY_COLUMNS)
    assert df["objective"].iloc[0] == "velocity"
    assert np.isnan(df["period_us_median"].iloc[0]) and np.isnan(df["kinetic_energy_js"].iloc[0])
