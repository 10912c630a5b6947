"""The objectives' summary columns (forceqp.bench.metrics): their place in the summary, the
acceleration and drift definitions on synthetic traces with known answers, the kinetic energy
and manipulability against Pinocchio and numpy on a real trace; the --objectives axis of the
bench plan and of the sweep; the export's P and q of a kinetic run against the mass matrix."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest

import forceqp
from forceqp.bench import export, matrix, metrics, sweep
from forceqp.errors import SettingError
from forceqp.loop.recorder import COLUMNS
from forceqp.scenario import load_scenario
from forceqp.scenario.build import robot_model

DT = 0.001


def _trace(omega: np.ndarray, theta: np.ndarray | None = None) -> pd.DataFrame:
    n = omega.shape[0]
    df = pd.DataFrame(np.zeros((n, len(COLUMNS))), columns=list(COLUMNS))
    df["t"] = np.arange(n) * DT
    df["status"] = "optimal"
    df["fallback"] = 0
    df["adapt_skipped"] = 0
    for i, a in enumerate([0.36, 0.42, 0.40, 0.26], start=1):
        df[f"a_hat_{i}"] = a
    for i in range(7):
        df[f"dtheta_{i + 1}"] = omega[:, i]
        if theta is not None:
            df[f"theta_{i + 1}"] = theta[:, i]
    return df


def _info(**extra) -> dict:
    base = {"name": "syn", "task": "pose", "dt": DT, "duration": 1.0, "settle_time": 0.2,
            "segment_starts": [0.0], "normal": [0.0, 0.0, 1.0], "lengths": [0.36, 0.42, 0.40, 0.26],
            "theta_min": [-2.0] * 7, "theta_max": [2.0] * 7, "dtheta_min": [-2.0] * 7,
            "dtheta_max": [2.0] * 7}
    base.update(extra)
    return base


def test_new_columns_sit_after_qdot_track_err_max_and_objective_after_adaptation():
    cols = list(metrics.SUMMARY_COLUMNS)
    i = cols.index("qdot_track_err_max")
    assert cols[i + 1: i + 6] == ["accel_max_rad_s2", "accel_violation_rad_s2", "kinetic_energy_js",
                                  "joint_drift_rad", "manipulability_min"]
    assert cols[cols.index("adaptation") + 1] == "objective"
    assert metrics.SUMMARY_DTYPES["objective"] == "str"


def test_acceleration_columns_on_a_known_command():
    omega = np.zeros((100, 7))
    omega[10:, 2] = 0.004          # a step of 0.004 rad/s at k = 10: 4 rad/s²
    omega[50:, 5] = -0.03          # a step of −0.03 at k = 50: 30 rad/s²
    omega[0, 0] = 0.001            # from rest at k = 0: 1 rad/s²
    tr = _trace(omega)
    row = metrics.summarize(tr, _info(), solver="s", profile="default")
    assert row["accel_max_rad_s2"] == pytest.approx(30.0, rel=1e-12)
    assert row["accel_violation_rad_s2"] == 0.0  # no limits
    limits = [0.5, 10.0, 3.0, 10.0, 10.0, 25.0, 10.0]
    row = metrics.summarize(tr, _info(acceleration_limits=limits), solver="s", profile="default")
    assert row["accel_violation_rad_s2"] == pytest.approx(5.0, rel=1e-9)  # 30 − 25 beats 4 − 3, 1 − 0.5
    assert math.isnan(row["kinetic_energy_js"]) and math.isnan(row["manipulability_min"])


def test_joint_drift_over_one_period_interpolated():
    t = np.arange(1000) * DT
    theta = np.zeros((1000, 7))
    theta[:, 1] = 0.3 * t            # a drift of 0.3 rad/s on joint 2
    theta[:, 4] = np.sin(2 * np.pi * t / 0.37)  # periodic with T = 0.37 s: no drift
    tr = _trace(np.zeros((1000, 7)), theta)
    row = metrics.summarize(tr, _info(path_period=0.37), solver="s", profile="default")
    assert row["joint_drift_rad"] == pytest.approx(math.hypot(0.3 * 0.37, 0.0), abs=2e-4)
    assert math.isnan(metrics.summarize(tr, _info(path_period=None), solver="s",
                                        profile="default")["joint_drift_rad"])
    # a run shorter than settle + T
    assert math.isnan(metrics.summarize(tr, _info(path_period=0.9), solver="s",
                                        profile="default")["joint_drift_rad"])


def test_path_period_of_the_shipped_paths():
    assert metrics.path_period(load_scenario("circle").path) == pytest.approx(2 * math.pi / 0.5)
    assert metrics.path_period(load_scenario("panda-circle-kinetic").path) == pytest.approx(2 * math.pi / 0.6)
    assert metrics.path_period(load_scenario("fixed-points").path) is None


def test_kinetic_energy_and_manipulability_against_pinocchio_and_numpy():
    sc = load_scenario("panda-circle-kinetic").with_overrides(duration=0.05)
    tr = forceqp.simulate(sc, solver="qpsolvers:daqp")
    dyn = metrics.dynamics_series(tr, sc)
    robot = robot_model(sc)
    p = sc.robot.params
    model = robot.pinocchio_model(p)  # the plant's true arm
    data = model.createData()
    th = tr[[f"theta_{i}" for i in range(1, 8)]].to_numpy()
    om = tr[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    ke = np.array([0.5 * om[k] @ pin.crba(model, data, th[k]) @ om[k] for k in range(len(tr))])
    assert np.allclose(dyn["kinetic_energy_j"], ke, rtol=1e-12, atol=1e-15)
    pin_w = []
    fid = model.getFrameId(robot.tool_frame)
    for k in range(len(tr)):
        J = pin.computeFrameJacobian(model, data, th[k], fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        pin_w.append(math.sqrt(np.linalg.det(J @ J.T)))
    assert np.allclose(dyn["manipulability"], pin_w, rtol=1e-9)
    row = metrics.summarize(tr, metrics.scenario_info(sc), solver="qpsolvers:daqp", profile="default",
                            dynamics=dyn)
    assert row["kinetic_energy_js"] == pytest.approx(ke.sum() * sc.dt, rel=1e-12)
    assert row["manipulability_min"] == pytest.approx(min(pin_w), rel=1e-9)
    assert row["objective"] == "kinetic"


def test_bench_plan_objective_axis():
    cells = matrix.plan(["panda-circle-kinetic", "circle"], ["qpsolvers:daqp"], ["default"],
                        duration=0.01, objective_names=["velocity", "kinetic"])
    labels = [(sc.name, c.label, sc.controller.objective) for c, sc in cells]
    assert labels == [("panda-circle-kinetic", "qpsolvers:daqp~velocity", "velocity"),
                      ("panda-circle-kinetic", "qpsolvers:daqp", "kinetic"),
                      ("circle", "qpsolvers:daqp", "velocity"),
                      ("circle", "qpsolvers:daqp~kinetic", "kinetic")]
    fps = {matrix.cell_fingerprint(c, sc) for c, sc in cells}
    assert len(fps) == 4
    with pytest.raises(SettingError, match="--objectives: unknown objective 'energy'"):
        matrix.plan(["circle"], ["reference"], ["default"], objective_names=["energy"])


def test_bench_cells_carry_their_objective(tmp_path):
    res = matrix.run_bench(["panda-circle-kinetic"], ["qpsolvers:daqp"], duration=0.03, out=tmp_path,
                           quiet=True, figures=False, objective_names=["velocity", "kinetic"])
    rows = {r["objective"]: r for r in res.rows}
    assert set(rows) == {"velocity", "kinetic"}
    for r in rows.values():
        assert np.isfinite(r["kinetic_energy_js"]) and r["kinetic_energy_js"] > 0
    assert rows["velocity"]["kinetic_energy_js"] != rows["kinetic"]["kinetic_energy_js"]
    assert (tmp_path / "panda-circle-kinetic" / "qpsolvers_daqp_velocity" / "summary.csv").is_file()


def test_sweep_objective_axis(tmp_path):
    res = sweep.run_sweep("panda-circle-kinetic", 1, ["qpsolvers:daqp"], tmp_path, duration=0.02,
                          jobs=1, objective_names=["velocity", "kinetic"])
    assert sorted(res.sweep["objective"]) == ["kinetic", "velocity"]
    assert sorted(res.robustness["objective"]) == ["kinetic", "velocity"]
    assert (res.sweep["error"] == "").all()
    with pytest.raises(SettingError, match="listed twice"):
        sweep.run_sweep("circle", 1, ["reference"], tmp_path / "x", objective_names=["kinetic", "kinetic"])


def test_export_of_a_kinetic_run_is_the_problems_the_loop_solved():
    sc = load_scenario("panda-circle-kinetic").with_overrides(duration=0.02)
    data = export.record_problems(sc, solver="qpsolvers:daqp")
    tr = forceqp.simulate(sc, solver="qpsolvers:daqp")  # the same deterministic loop
    robot = robot_model(sc)
    model = robot.pinocchio_model(sc.robot.params_estimate)  # the controller's model p̂(0)
    d = model.createData()
    K = data["P"].shape[0]
    assert data["P"].shape == (K, 7, 7) and data["q"].shape == (K, 7)
    for k in range(K):
        th = tr[[f"theta_{i}" for i in range(1, 8)]].to_numpy()[k]
        M = pin.crba(model, d, th)
        assert np.allclose(data["P"][k], M, rtol=1e-13, atol=1e-15)
        assert not data["q"][k].any()
    rep = export.record_problems(load_scenario("panda-circle-repetitive").with_overrides(duration=0.02),
                                 solver="qpsolvers:daqp")
    assert np.array_equal(rep["P"][0], np.eye(7)) and np.abs(rep["q"][-1]).max() > 0
