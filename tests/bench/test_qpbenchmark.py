"""The qpbenchmark test set (benchmarks/qpbenchmark/forceqp_steps.py): its sampling rule, its
scenario list, and a real ``qpbenchmark ... run`` on two solvers over a few problems, with no
terminal input, checked through the CSV it writes."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import forceqp

ROOT = Path(__file__).resolve().parents[2]
TEST_SET = ROOT / "benchmarks" / "qpbenchmark" / "forceqp_steps.py"
#: qpbenchmark 2.7.1's results columns (qpbenchmark/results.py), in order.
CSV_COLUMNS = ["problem", "solver", "settings", "runtime", "found", "primal_residual", "dual_residual",
               "duality_gap"]
#: qpbenchmark's default settings groups (qpbenchmark/test_set.py).
SETTINGS = {"default", "high_accuracy", "low_accuracy", "mid_accuracy"}
NAME = re.compile(r"^(?P<scenario>[a-z0-9-]+)_k(?P<step>\d{6})_(?P<kind>feasible|infeasible)$")


def _module():
    spec = importlib.util.spec_from_file_location("forceqp_steps_under_test", TEST_SET)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _qpbenchmark() -> str:
    exe = Path(sys.executable).parent / "qpbenchmark"
    found = str(exe) if exe.is_file() else shutil.which("qpbenchmark")
    assert found, "the qpbenchmark command is missing (pip install '.[test]')"
    return found


def test_sampling_rule_on_a_literal_status_list():
    mod = _module()
    status = np.array(["infeasible"] * 3 + ["optimal"] * 7)
    good, bad = mod.sample_steps(status, 6)
    assert bad.tolist() == [0, 2]          # ceil(6 / 4) = 2 of the 3 infeasible steps, first and last
    assert good.tolist() == [3, 5, 7, 9]   # 4 of the 7 optimal steps, evenly spaced
    good, bad = mod.sample_steps(np.array(["optimal"] * 5), 3)
    assert bad.tolist() == [] and good.tolist() == [0, 2, 4]
    assert mod.spaced(np.arange(4), 9).tolist() == [0, 1, 2, 3]


def test_every_shipped_scenario_is_in_the_set(monkeypatch):
    monkeypatch.setenv("FORCEQP_QPB_SECONDS", "0.2")
    monkeypatch.setenv("FORCEQP_QPB_PROBLEMS", "20")
    monkeypatch.delenv("FORCEQP_QPB_SCENARIOS", raising=False)
    ts = _module().ForceqpSteps()
    names = [p.name for p in ts]
    assert len(names) == len(set(names))
    parsed = [NAME.match(n) for n in names]
    assert all(parsed), names
    assert {m["scenario"] for m in parsed} == set(forceqp.shipped_scenarios())
    # the chapter's scenarios all start with infeasible steps (the first-contact transient)
    assert any(m["kind"] == "infeasible" for m in parsed) and any(m["kind"] == "feasible" for m in parsed)
    p = next(iter(ts))
    assert p.P.shape == (7, 7) and p.G is None and p.A.shape[1] == 7
    np.testing.assert_array_equal(p.P, 2 * np.eye(7))


def test_qpbenchmark_run_on_two_solvers_writes_the_csv(tmp_path):
    env = dict(os.environ, FORCEQP_QPB_SCENARIOS="fixed-point-pjmi", FORCEQP_QPB_PROBLEMS="8",
               FORCEQP_QPB_SECONDS="1.0", FORCEQP_QPB_AUTHOR="forceqp-ci")
    csv = tmp_path / "forceqp_steps.csv"
    for solver in ("daqp", "osqp"):
        res = subprocess.run([_qpbenchmark(), str(TEST_SET), "--results-path", str(csv), "run",
                              "--solver", solver], cwd=tmp_path, env=env, stdin=subprocess.DEVNULL,
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr[-3000:]
    df = pd.read_csv(csv)
    assert list(df.columns) == CSV_COLUMNS
    # one row per problem x solver x settings
    assert len(df) == 8 * 2 * 4
    assert not df.duplicated(["problem", "solver", "settings"]).any()
    assert set(df.solver) == {"daqp", "osqp"} and set(df.settings) == SETTINGS
    kinds = df.problem.map(lambda n: NAME.match(n)["kind"])
    assert {NAME.match(n)["scenario"] for n in df.problem} == {"fixed-point-pjmi"}
    assert (kinds == "infeasible").sum() == 2 * 2 * 4  # ceil(8 / 4) infeasible problems
    assert df.found.dtype == bool and (df.runtime > 0).all()
    feasible, infeasible = df[kinds == "feasible"], df[kinds == "infeasible"]
    # no solver can satisfy an infeasible step; both report it
    assert not infeasible.found.any()
    # DAQP (active set, exact) solves every feasible step to machine precision at every setting
    daqp = feasible[feasible.solver == "daqp"]
    assert daqp.found.all() and (daqp.primal_residual < 1e-9).all() and (daqp.dual_residual < 1e-9).all()
    # OSQP finds them, to its tolerance at the high-accuracy setting (eps_abs 1e-9)
    osqp = feasible[feasible.solver == "osqp"]
    assert osqp.found.all()
    assert (osqp[osqp.settings == "high_accuracy"].primal_residual < 1e-7).all()
    report = (tmp_path / "forceqp_steps.md").read_text(encoding="utf-8")
    assert "| Number of problems | 8 |" in report and "@forceqp-ci" in report


def test_a_bad_sample_variable_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("FORCEQP_QPB_PROBLEMS", "many")
    with pytest.raises(SystemExit, match="FORCEQP_QPB_PROBLEMS='many' is not an integer"):
        _module().ForceqpSteps()
    monkeypatch.setenv("FORCEQP_QPB_PROBLEMS", "8")
    monkeypatch.setenv("FORCEQP_QPB_SCENARIOS", "nowhere")
    with pytest.raises(SystemExit, match="unknown scenario"):
        _module().ForceqpSteps()


def test_the_six_joint_arm_joins_the_set_with_its_own_size(monkeypatch):
    """Issue #11: the ur5e's recorded steps are 6-variable problems (export's n is the arm's)."""
    monkeypatch.setenv("FORCEQP_QPB_SCENARIOS", "ur5e-circle")
    monkeypatch.setenv("FORCEQP_QPB_SECONDS", "0.3")
    monkeypatch.setenv("FORCEQP_QPB_PROBLEMS", "6")
    ts = _module().ForceqpSteps()
    probs = list(ts)
    assert len(probs) == 6 and all(NAME.match(p.name)["scenario"] == "ur5e-circle" for p in probs)
    for p in probs:
        assert p.P.shape == (6, 6) and p.A.shape == (6, 6) and p.lb.shape == (6,)
        np.testing.assert_array_equal(p.P, 2 * np.eye(6))
    assert "ur5e-circle" in ts.description
