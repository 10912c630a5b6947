"""Closed loop on the shipped robot scenarios (iiwa14, panda, UR5e) over their full durations:
the exact backends track the circle within 1 mm after the settle time, the bounded backends
keep every joint angle and velocity inside its limits (1e-6), the 6×6 task of the UR5e and the
3-row position task run with every kind of backend."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import forceqp
from forceqp.scenario import load_scenario

ROBOT_SCENARIOS = ("iiwa14-circle", "panda-circle", "ur5e-circle")


def _tangential_after_settle(tr, sc):
    st = tr[tr.t >= sc.settle_time]
    e = st[["x", "y", "z"]].to_numpy() - st[["x_d", "y_d", "z_d"]].to_numpy()
    n = sc.surface.normal
    return np.linalg.norm(e - np.outer(e @ n, n), axis=1)


@pytest.mark.parametrize("name", ROBOT_SCENARIOS)
@pytest.mark.parametrize("solver", ["reference", "proxqp", "rnn"])
def test_robot_scenario_full_run(name, solver):
    sc = load_scenario(name)
    tr = forceqp.simulate(sc, solver=solver)
    assert not tr.attrs["diverged"] and len(tr) == sc.steps
    n = sc.robot.n
    assert [c for c in tr.columns if c.startswith("theta_")] == [f"theta_{i}" for i in range(1, n + 1)]
    assert tr.angle_violation.max() <= 1e-6
    assert tr.velocity_violation.max() <= 1e-6
    e_t = _tangential_after_settle(tr, sc)
    assert e_t.max() < 1e-3
    st = tr[tr.t >= sc.settle_time]
    # the chapter's law: K̂p learns slowly; measured mean − 20 N: 1.36 / 1.36 / 1.34 (iiwa14),
    # 1.36 / 1.36 / 1.32 (panda), 1.36 / 1.36 / 1.33 (ur5e) N for reference / proxqp / rnn
    assert abs(st.force_true_n.mean() - 20.0) < 2.0
    if solver != "rnn":  # exact: the fallback only at the impact / approach
        assert tr.fallback.sum() < 50


@pytest.mark.parametrize("solver", ["osqp", "clarabel", "pjmi-clip", "qpsolvers:daqp"])
def test_square_6x6_task_on_the_ur5e(solver):
    sc = load_scenario("ur5e-circle")
    assert sc.rows == sc.robot.n == 6
    tr = forceqp.simulate(sc, solver=solver, duration=4.0)
    assert not tr.attrs["diverged"]
    assert tr.angle_violation.max() <= 1e-6 and tr.velocity_violation.max() <= 1e-6
    assert _tangential_after_settle(tr, sc).max() < 1e-3


@pytest.mark.parametrize("solver", ["reference", "osqp", "rnn", "pjmi"])
def test_position_task_on_the_panda(solver):
    sc = dataclasses.replace(load_scenario("panda-circle"), task="position")
    assert sc.rows == 3
    tr = forceqp.simulate(sc, solver=solver, duration=4.0)
    assert not tr.attrs["diverged"]
    assert _tangential_after_settle(tr, sc).max() < 1e-3
