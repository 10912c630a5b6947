"""The forceqp command line end to end (short durations): files, exact columns and dtypes,
meta.json keys, figures, joint-limit behaviour, and every error path (exit 2, one line)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import forceqp
from forceqp.bench import metrics
from forceqp.cli import main
from forceqp.scenario import load_scenario, shipped_scenarios
from forceqp.loop.recorder import COLUMNS, columns
from support import ERD_UR5, ur5_doc

#: summary.csv's columns, copied literally from the bench issue (#4, "summary.csv — exact columns"),
#: not from the code's own constant, with the columns later issues added where they say:
#: `robot` right after `scenario` (issue #11); `plant` right after `robot`, `impact_peak_n` after
#: `force_err_max_n`, `qdot_track_err_max` after `peak_qdot_norm` (issue #12, physics plant);
#: `adaptation` right after `profile` (issue #13, adaptation laws); `normal_err_rmse_deg` after
#: `impact_peak_n` (issue #21, contact).
ISSUE_SUMMARY_COLUMNS = (
    "scenario, robot, plant, solver, profile, adaptation, objective, task, dt, duration, steps, pos_rmse_m, pos_err_max_m, "
    "ori_rmse_rad, force_rmse_n, force_err_max_n, impact_peak_n, normal_err_rmse_deg, settle_time_s, "
    "max_angle_violation_rad, "
    "max_velocity_violation_rad_s, "
    "violation_steps, infeasible_steps, fallback_steps, failures, eq_residual_median, eq_residual_max, "
    "sol_err_median, sol_err_max, obj_gap_median, solve_us_median, solve_us_p99, solve_us_max, setup_us, "
    "step_us_median, period_us_median, deadline_misses, peak_qdot_norm, qdot_track_err_max, "
    "accel_max_rad_s2, accel_violation_rad_s2, kinetic_energy_js, joint_drift_rad, manipulability_min, "  # issue 20
    "kp_hat_final, kd_hat_final, "
    "lengths_err_final_m"
).split(", ")
#: meta.json's keys, literally from the bench issue, and the speed issue's throughput.
ISSUE_META_KEYS = ["forceqp", "git_commit", "python", "packages", "cpu", "cores", "command", "started",
                   "settings", "throughput"]
#: The kinematic-plant scenarios (every backend runs them to the end; on the physics plant
#: pjmi's unbounded command makes the state run away: tests/test_mujoco_plant.py).
SHIPPED = [s for s in shipped_scenarios() if load_scenario(s).plant.type == "kinematic"]
PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(p: Path) -> bool:
    return p.is_file() and p.stat().st_size > 1000 and p.read_bytes()[:8] == PNG


def _check_summary_file(path: Path, nrows: int) -> pd.DataFrame:
    with open(path, encoding="utf-8") as fh:
        assert fh.readline().rstrip("\n") == ",".join(ISSUE_SUMMARY_COLUMNS)
    df = pd.read_csv(path)  # plain read: the dtypes must come out right by themselves
    assert list(df.columns) == ISSUE_SUMMARY_COLUMNS
    assert len(df) == nrows
    for c, d in metrics.SUMMARY_DTYPES.items():
        if d == "str":
            assert df[c].dtype == object or pd.api.types.is_string_dtype(df[c]), c
        else:
            assert str(df[c].dtype) == d, (c, df[c].dtype)
    return df


def _check_against_trace(row: pd.Series, trace: pd.DataFrame, n: int = 7) -> None:
    """A few summary values recomputed with numpy straight from the trace's columns (n joints)."""
    omega = trace[[f"dtheta_{i}" for i in range(1, n + 1)]].to_numpy()
    status = trace["status"].astype(str).to_numpy()
    expect = {
        "steps": len(trace),
        "step_us_median": np.median(trace["step_us"]),
        "period_us_median": np.median(trace["period_us"]),
        "solve_us_median": np.median(trace["solve_us"]),
        "solve_us_p99": np.percentile(trace["solve_us"], 99),
        "solve_us_max": np.max(trace["solve_us"]),
        "eq_residual_median": np.median(trace["eq_residual"]),
        "eq_residual_max": np.max(trace["eq_residual"]),
        "max_angle_violation_rad": np.max(trace["angle_violation"]),
        "max_velocity_violation_rad_s": np.max(trace["velocity_violation"]),
        "violation_steps": np.sum((trace["angle_violation"] > 1e-6) | (trace["velocity_violation"] > 1e-6)),
        "infeasible_steps": np.sum(status == "infeasible"),
        "failures": np.sum(status != "optimal"),
        "fallback_steps": np.sum(trace["fallback"] != 0),
        "deadline_misses": np.sum(trace["step_us"] > 1000.0),
        "peak_qdot_norm": np.max(np.sqrt((omega ** 2).sum(axis=1))),
        "kp_hat_final": trace["kp_hat"].iloc[-1],
        "kd_hat_final": trace["kd_hat"].iloc[-1],
    }
    for c, v in expect.items():
        assert row[c] == pytest.approx(float(v), rel=1e-9, abs=1e-12), c
    # the period holds the step and the plant's step: never shorter than the step
    assert (trace["period_us"] >= trace["step_us"]).all()


def test_bench_every_shipped_scenario_with_three_backends(tmp_path, capsys):
    out = tmp_path / "res"
    rc = main(["bench", "--scenarios", *SHIPPED, "--solvers", "reference", "pjmi", "rnn",
               "--duration", "0.3", "--out", str(out), "--quiet"])
    assert rc == 0
    assert capsys.readouterr().err == ""          # --quiet
    df = _check_summary_file(out / "summary.csv", len(SHIPPED) * 3)
    assert not df.duplicated(["scenario", "solver", "profile"]).any()
    assert set(df["scenario"]) == set(SHIPPED) and set(df["solver"]) == {"reference", "pjmi", "rnn"}
    assert (df["steps"] == 300).all() and (df["duration"] == 0.3).all()
    # accuracy against the reference: the reference agrees with itself exactly
    ref = df[df["solver"] == "reference"]
    assert (ref["sol_err_max"] <= 1e-9).all()
    meta = json.loads((out / "meta.json").read_text())
    assert list(meta) == ISSUE_META_KEYS
    for pkg in ("numpy", "pin", "qpsolvers", "osqp", "proxsuite", "clarabel", "daqp", "quadprog",
                "piqp", "pandas", "cvxpy"):
        assert pkg in meta["packages"]
    assert set(meta["settings"]) == {"reference", "pjmi", "rnn"}
    assert meta["cores"] >= 1 and meta["command"].startswith("forceqp bench")
    for sc in SHIPPED:
        rb = load_scenario(sc).robot
        # the robot column (issue #11): the model name of every shipped scenario's [robot] table
        assert set(df.loc[df["scenario"] == sc, "robot"]) == {rb.model}
        for solver in ("reference", "pjmi", "rnn"):
            cdir = out / sc / solver
            with open(cdir / "trace.csv", encoding="utf-8") as fh:
                assert fh.readline().rstrip("\n") == ",".join(columns(rb.n, len(rb.lengths)))
            trace = pd.read_csv(cdir / "trace.csv")
            assert len(trace) == 300
            _check_summary_file(cdir / "summary.csv", 1)
            row = df[(df["scenario"] == sc) & (df["solver"] == solver)].iloc[0]
            _check_against_trace(row, trace, rb.n)
        assert _is_png(out / "figures" / f"{sc}.png")
    assert _is_png(out / "figures" / "comparison.png")
    readme = (out / "README.md").read_text()
    assert "## The chapter's claims" in readme and "| scenario |" in readme
    assert "figures/comparison.png" in readme
    # `forceqp plot DIR` redraws from the saved traces
    (out / "figures" / "circle.png").unlink()
    assert main(["plot", str(out)]) == 0
    assert _is_png(out / "figures" / "circle.png")


def test_run_writes_one_cell_with_settings(tmp_path):
    out = tmp_path / "run"
    rc = main(["run", "circle", "--solver", "osqp", "--profile", "high", "--duration", "0.3",
               "--set", "max_iter=2000", "--out", str(out)])
    assert rc == 0
    df = _check_summary_file(out / "summary.csv", 1)
    assert df.loc[0, "solver"] == "osqp" and df.loc[0, "profile"] == "high"
    assert list(pd.read_csv(out / "trace.csv").columns) == list(COLUMNS)
    meta = json.loads((out / "meta.json").read_text())
    assert list(meta) == ISSUE_META_KEYS
    assert meta["settings"]["osqp@high"]["max_iter"] == 2000
    assert _is_png(out / "figures" / "circle.png")


def test_run_no_figures_imports_neither_matplotlib_nor_cvxpy(tmp_path):
    out = tmp_path / "nofig"
    code = ("import sys; from forceqp.cli import main; "
            f"rc = main(['run', 'fixed-points', '--solver', 'reference', '--duration', '0.2', '--no-figures', "
            f"'--out', {str(out)!r}]); "
            "bad = [m for m in ('matplotlib', 'cvxpy') if m in sys.modules]; "
            "print(rc, bad); sys.exit(rc or bool(bad))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert (out / "trace.csv").is_file() and not (out / "figures").exists()


def test_joint_limits_pjmi_breaks_them_bounded_backends_keep_them(tmp_path):
    out = tmp_path / "limits"
    assert main(["bench", "--scenarios", "fixed-point-pjmi", "--solvers", "pjmi", "rnn", "reference", "osqp",
                 "--profile", "default", "high", "--duration", "1.0", "--out", str(out), "--quiet",
                 "--no-figures"]) == 0
    df = _check_summary_file(out / "summary.csv", 8)
    rows = {(r.solver, r.profile): r for r in df.itertuples()}
    pj = rows[("pjmi", "default")]
    assert pj.max_angle_violation_rad > 1e-3 and pj.violation_steps > 0
    assert pj.peak_qdot_norm > 2.0 * np.sqrt(7)      # far beyond what the ±2 rad/s box allows
    for key in (("rnn", "default"), ("rnn", "high"), ("reference", "default"), ("reference", "high"),
                ("osqp", "high")):
        r = rows[key]
        assert r.max_angle_violation_rad <= 1e-6, key
        assert r.max_velocity_violation_rad_s <= 1e-6, key
        assert r.violation_steps == 0, key
    cell = json.loads((out / "fixed-point-pjmi" / "pjmi" / "cell.json").read_text())
    assert cell["stats"]["angle_excursions"], "the excursion is recorded for the README's claims"
    readme = (out / "README.md").read_text()
    assert "θ6 exceeds its upper bound" in readme


# --------------------------------------------------------------------------------------
# error paths: exit 2, one line on stderr, nothing written


@pytest.fixture()
def bad_toml(tmp_path) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\nduration = [1.0,\n')
    return p


def _errors(tmp_path: Path, bad_toml: Path) -> list[tuple[list[str], list[str]]]:
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    out = str(tmp_path / "out")
    return [
        (["run", "circle", "--solver", "nosuch", "--out", out], ["nosuch", "osqp", "reference", "pjmi"]),
        (["run", "nosuch", "--solver", "osqp", "--out", out], ["nosuch", *SHIPPED]),
        (["run", str(bad_toml), "--solver", "osqp", "--out", out], ["malformed TOML"]),
        (["run", str(tmp_path / "missing.toml"), "--solver", "osqp", "--out", out], ["no such scenario file"]),
        (["run", "circle", "--solver", "osqp", "--set", "nosuch=1", "--out", out], ["nosuch", "max_iter"]),
        (["run", "circle", "--solver", "osqp", "--set", "max_iter=abc", "--out", out], ["max_iter"]),
        (["run", "circle", "--solver", "osqp", "--set", "noequals", "--out", out], ["key=value"]),
        (["run", "circle", "--solver", "osqp", "--profile", "ultra", "--out", out], ["ultra", "default", "high"]),
        (["bench", "--solvers", "osqp", "--profile", "ultra", "--out", out], ["ultra"]),
        (["run", "circle", "--solver", "osqp", "--out", str(afile / "sub")], ["afile", "file"]),
        (["bench", "--scenarios", "circle", "--solvers", "osqp", "--out", str(afile / "sub")], ["file"]),
        (["run", "circle", "--solver", "osqp", "--duration", "-1", "--out", out], ["--duration"]),
        (["run", "circle", "--solver", "osqp", "--duration", "abc", "--out", out], ["--duration"]),
        (["run", "circle", "--solver", "osqp", "--duration", "nan", "--out", out], ["--duration"]),
        (["bench", "--duration", "0", "--out", out], ["--duration"]),
        (["run", "circle", "--solver", "osqp", "--dt", "-0.001", "--out", out], ["--dt"]),
        (["bench", "--solvers", "nosuch", "--out", out], ["nosuch", "osqp"]),
        (["bench", "--scenarios", "nosuch", "--out", out], ["nosuch", *SHIPPED]),
        (["bench", "--jobs", "0", "--out", out], ["--jobs"]),
        (["run", "circle", "--out", out], ["--solver"]),
        (["nosuchcommand"], ["nosuchcommand"]),
        (["plot", str(tmp_path / "empty")], ["empty"]),
    ]


def test_every_error_path_exits_2_with_one_line(tmp_path, bad_toml, capsys):
    (tmp_path / "empty").mkdir()
    for argv, words in _errors(tmp_path, bad_toml):
        rc = main(argv)
        cap = capsys.readouterr()
        lines = cap.err.strip("\n").split("\n")
        assert rc == 2, (argv, cap.err)
        assert len(lines) == 1 and lines[0].startswith("forceqp"), (argv, cap.err)
        for w in words:
            assert w in lines[0], (argv, w, lines[0])
        assert not (tmp_path / "out").exists(), argv
        assert not (tmp_path / "empty" / "figures").exists()


def test_exit_status_of_the_module_entry_point(tmp_path):
    res = subprocess.run([sys.executable, "-m", "forceqp", "run", "circle", "--solver", "nosuch",
                          "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "valid:" in res.stderr
    res = subprocess.run([sys.executable, "-m", "forceqp", "solvers"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "reference" in res.stdout and "osqp" in res.stdout
    res = subprocess.run([sys.executable, "-m", "forceqp", "scenarios"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and all(s in res.stdout for s in SHIPPED)


# -- any arm (issue #11) -----------------------------------------------------------------------


def test_robots_lists_the_shipped_robots(capsys):
    assert main(["robots"]) == 0
    lines = capsys.readouterr().out.splitlines()
    table = {ln.split()[0]: ln.split()[1:3] for ln in lines[1:]}
    # name, DOF, end-effector frame: literally from issue #11 (iiwa14, panda, ur5e with 6 DOF) and
    # the chapter's arm; each shipped URDF holds the frame listed
    assert table["iiwa-dh"][0] == "7" and table["iiwa14"][0] == "7" and table["panda"][0] == "7"
    assert table["ur5e"][0] == "6"
    import pinocchio as pin

    from forceqp.robots.registry import ROBOTS

    for name in ("iiwa14", "panda", "ur5e"):
        assert pin.buildModelFromUrdf(str(ROBOTS[name].path)).existFrame(table[name][1]), name
    assert all(ln.rstrip() != ln.split()[0] for ln in lines[1:])  # a source on every line


def test_run_a_third_party_urdf_named_by_absolute_path_with_figures(tmp_path):
    """`forceqp run my.toml` with example-robot-data's UR5 (a URDF nobody here wrote)."""
    import xml.etree.ElementTree as ET


    urdf = ERD_UR5
    toml = tmp_path / "my.toml"
    toml.write_text(ur5_doc(urdf=urdf), encoding="utf-8")
    out = tmp_path / "run"
    assert main(["run", str(toml), "--solver", "reference", "--duration", "0.4", "--replay", "--out", str(out)]) == 0
    df = _check_summary_file(out / "summary.csv", 1)
    assert df.loc[0, "robot"] == ET.parse(urdf).getroot().get("name")  # the URDF's own robot name
    trace = pd.read_csv(out / "trace.csv")
    assert "theta_6" in trace.columns and "theta_7" not in trace.columns
    _check_against_trace(df.iloc[0], trace, 6)
    assert _is_png(out / "figures" / "user.png") and (out / "replay.html").is_file()


@pytest.mark.parametrize("scenario", ["panda-circle", "ur5e-circle"])
def test_run_a_shipped_robot_scenario_with_figures(tmp_path, scenario):
    out = tmp_path / scenario
    assert main(["run", scenario, "--solver", "rnn", "--duration", "0.4", "--out", str(out)]) == 0
    df = _check_summary_file(out / "summary.csv", 1)
    assert df.loc[0, "robot"] == scenario.split("-")[0]
    assert (df.loc[0, "scenario"], df.loc[0, "solver"]) == (scenario, "rnn")
    assert _is_png(out / "figures" / f"{scenario}.png")
    # the trace is the library's run of that scenario and backend (the oracle: forceqp.simulate)
    trace = pd.read_csv(out / "trace.csv")
    sc = forceqp.load_scenario(scenario)
    n = sc.robot.n
    _check_against_trace(df.iloc[0], trace, n)
    lib = forceqp.simulate(sc, solver="rnn", duration=0.4)
    cols = [f"theta_{i}" for i in range(1, n + 1)] + ["x", "y", "z", "force_true_n", "kp_hat"]
    assert len(trace) == len(lib) == 400 and f"theta_{n + 1}" not in trace.columns
    # (the CSV keeps 12 significant digits)
    np.testing.assert_allclose(trace[cols].to_numpy(), lib[cols].to_numpy(), rtol=1e-11, atol=1e-12)


def test_laws_lists_the_three_laws_of_issue_13(capsys):
    assert main(["laws"]) == 0
    lines = capsys.readouterr().out.splitlines()
    # literally the laws issue #13 names, one line each with a description
    assert [ln.split()[0] for ln in lines] == ["chapter", "normalized", "rls"]
    assert all(len(ln.split()) > 3 for ln in lines)


def test_bench_with_an_unknown_law_is_one_line_exit_2(tmp_path, capsys):
    assert main(["bench", "--scenarios", "circle", "--laws", "nosuch", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "nosuch" in err and "rls" in err
    assert not (tmp_path / "o").exists()
