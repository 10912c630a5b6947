"""Faults in the loop (robustness issue): one test per fault of the ``[faults]`` table and per
hostile scenario (far target, joint limit, singular start).

For each, with every bounded backend (reference, osqp, proxqp: QP solvers with the loop's
fallback; rnn: the chapter's network, bounded by its projection P_Ω) the contract is

* the loop runs to the end: len(trace) == steps and not diverged, no exception escapes;
* every bound is kept at every step: angle_violation and velocity_violation ≤ 1e-6
  (θ_k in [θ_min, θ_max], ω_k in [θ̇_min, θ̇_max]);
* failures and fallbacks are counted: a QP backend's step falls back exactly when its status
  is not ``optimal`` or its output fails the loop's check (‖Aω − b‖∞ or the box violation
  above the profile's tolerance); the chapter's methods never fall back; the summary columns
  failures / fallback_steps / infeasible_steps equal the trace's counts;
* adaptation skips its update exactly on steps with a non-finite force reading
  (``adapt_skipped``), and the estimates K̂p, K̂d, â stay finite inside their positive ranges.

``pjmi`` (unbounded by design, eq. 3.7) is run too, for "no exception escapes" and "the run is
either complete or reported as diverged".
"""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

import forceqp
from forceqp.bench import metrics
from forceqp.scenario import scenario_from_dict
from forceqp.solvers.base import CHECK_TOL

BOUNDED = ("reference", "osqp", "proxqp", "rnn")
QP = ("reference", "osqp", "proxqp")
TOL = 1e-6


def circle_dict(duration: float = 1.0) -> dict:
    d = tomllib.loads(resources.files("forceqp.scenario.shipped").joinpath("circle.toml").read_text("utf-8"))
    d["duration"] = duration
    return copy.deepcopy(d)


def run(d: dict, solver: str, settings: dict | None = None):
    sc = scenario_from_dict(d, source="<test>")
    trace = forceqp.simulate(sc, solver=solver, settings=settings)
    return sc, trace


def check_contract(sc, trace, solver: str) -> dict:
    """The common assertions (module docstring); returns the summary row."""
    assert len(trace) == sc.steps
    assert trace.attrs["diverged"] is False
    assert float(trace["angle_violation"].max()) <= TOL
    assert float(trace["velocity_violation"].max()) <= TOL
    theta = trace[[f"theta_{i}" for i in range(1, 8)]].to_numpy()
    omega = trace[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    rb = sc.robot
    assert np.all(theta >= rb.theta_min - TOL) and np.all(theta <= rb.theta_max + TOL)
    assert np.all(omega >= rb.dtheta_min - TOL) and np.all(omega <= rb.dtheta_max + TOL)
    assert np.isfinite(omega).all()
    check_fallbacks(trace, solver)
    check_estimates(sc, trace)
    row = metrics.summarize(trace, metrics.scenario_info(sc), solver=solver, profile="default")
    status = trace["status"].to_numpy()
    assert row["steps"] == sc.steps
    assert row["failures"] == int(np.count_nonzero(status != "optimal"))
    assert row["infeasible_steps"] == int(np.count_nonzero(status == "infeasible"))
    assert row["fallback_steps"] == int(trace["fallback"].sum())
    assert row["violation_steps"] == 0
    return row


def check_fallbacks(trace, solver: str) -> None:
    fb = trace["fallback"].to_numpy()
    assert set(np.unique(fb)) <= {0, 1}
    if solver in QP:
        tol = CHECK_TOL["default"]
        expected = ((trace["status"] != "optimal") | (trace["eq_residual"] > tol)
                    | (trace["box_violation"] > tol)).to_numpy()
        np.testing.assert_array_equal(fb, expected.astype(int))
    else:
        assert fb.sum() == 0


def check_estimates(sc, trace) -> None:
    ct = sc.controller
    kp, kd = trace["kp_hat"].to_numpy(), trace["kd_hat"].to_numpy()
    a = trace[[f"a_hat_{i}" for i in range(1, 5)]].to_numpy()
    for v, (lo, hi) in ((kp, ct.stiffness_range), (kd, ct.damping_range), (a, ct.length_range)):
        assert np.isfinite(v).all()
        assert lo > 0
        assert np.all(v >= lo) and np.all(v <= hi)
    # adaptation skips exactly on non-finite readings
    skipped = trace["adapt_skipped"].to_numpy()
    np.testing.assert_array_equal(skipped, (~np.isfinite(trace["force_n"].to_numpy())).astype(int))


def check_pjmi(d: dict) -> None:
    sc, trace = run(d, "pjmi")  # no exception escapes
    assert trace.attrs["diverged"] in (True, False)
    assert 1 <= len(trace) <= sc.steps
    if not trace.attrs["diverged"]:
        assert len(trace) == sc.steps
    assert trace["fallback"].sum() == 0


# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("solver", BOUNDED)
def test_sensor_noise_and_bias(solver):
    d = circle_dict(1.0)
    d["faults"] = {"force_noise_std": 0.5, "force_bias": 1.0, "seed": 3}
    sc, trace = run(d, solver)
    check_contract(sc, trace, solver)
    err = (trace["force_n"] - trace["force_true_n"]).to_numpy()
    assert np.isfinite(err).all() and trace["adapt_skipped"].sum() == 0
    # the reading is truth + 1 N bias + N(0, 0.5²) noise (1000 draws: 5σ bounds)
    assert abs(err.mean() - 1.0) < 5 * 0.5 / np.sqrt(err.size)
    assert 0.45 < err.std() < 0.55


def test_sensor_noise_and_bias_pjmi():
    d = circle_dict(1.0)
    d["faults"] = {"force_noise_std": 0.5, "force_bias": 1.0, "seed": 3}
    check_pjmi(d)


@pytest.mark.parametrize("solver", BOUNDED)
def test_sensor_dropout(solver):
    d = circle_dict(1.0)
    d["faults"] = {"dropout_start": 0.3, "dropout_duration": 0.2}
    sc, trace = run(d, solver)
    check_contract(sc, trace, solver)
    t = trace["t"].to_numpy()
    window = (t >= 0.3) & (t < 0.5)
    assert window.sum() == 200
    np.testing.assert_array_equal(np.isnan(trace["force_n"].to_numpy()), window)
    np.testing.assert_array_equal(trace["adapt_skipped"].to_numpy(), window.astype(int))
    np.testing.assert_array_equal(trace["force_true_n"].to_numpy()[window] > 0, True)  # in contact
    # no update in the window: every estimate keeps the value of the step before it
    k0, k1 = int(np.argmax(window)), int(len(t) - np.argmax(window[::-1]) - 1)
    for c in ("kp_hat", "kd_hat", "a_hat_1", "a_hat_2", "a_hat_3", "a_hat_4"):
        v = trace[c].to_numpy()
        assert np.all(v[k0:k1 + 1] == v[k0 - 1]), c
    # and adaptation resumes after it
    assert trace["adapt_skipped"].to_numpy()[k1 + 1:].sum() == 0


def test_sensor_dropout_pjmi():
    d = circle_dict(1.0)
    d["faults"] = {"dropout_start": 0.3, "dropout_duration": 0.2}
    check_pjmi(d)


@pytest.mark.parametrize("solver", BOUNDED)
def test_loss_of_contact(solver):
    d = circle_dict(1.0)
    d["faults"] = {"contact_loss_time": 0.5}  # the surface moves 5 cm away at t = 0.5 s
    sc, trace = run(d, solver)
    check_contract(sc, trace, solver)
    t, f = trace["t"].to_numpy(), trace["force_true_n"].to_numpy()
    before, after = t < 0.5, t >= 0.5
    assert f[before][-1] > 0
    # the chapter's law has no contact recovery (tests/test_recovery.py runs it on): the
    # controller settles "into" the old plane and never finds the moved surface
    assert np.all(f[after] == 0.0)
    cs = trace["contact_state"].to_numpy()
    assert np.all(cs[t >= 0.1] == 1) and not (cs == 2).any()
    # no force information → Ŵ frozen from the loss on (the contact gate of NOTES.md)
    for c in ("kp_hat", "kd_hat"):
        v = trace[c].to_numpy()[after]
        assert np.all(v == v[0]), c


def test_loss_of_contact_pjmi():
    d = circle_dict(1.0)
    d["faults"] = {"contact_loss_time": 0.5}
    check_pjmi(d)


@pytest.mark.parametrize("solver", BOUNDED)
def test_stiffness_jump(solver):
    d = circle_dict(1.0)
    d["faults"] = {"stiffness_jump_time": 0.5, "stiffness_jump_factor": 4.0}
    sc, trace = run(d, solver)
    check_contract(sc, trace, solver)
    t, f = trace["t"].to_numpy(), trace["force_true_n"].to_numpy()
    k = int(np.argmax(t >= 0.5))
    assert f[k - 1] > 0 and f[k] > 2.5 * f[k - 1]  # k_p × 4 at unchanged penetration


def test_stiffness_jump_pjmi():
    d = circle_dict(1.0)
    d["faults"] = {"stiffness_jump_time": 0.5, "stiffness_jump_factor": 4.0}
    check_pjmi(d)


def far_target(d: dict) -> dict:
    d["path"] = {"type": "points", "points": [[-0.1, -0.6, 0.094], [2.0, -2.0, 0.094]],
                 "times": [0.0, 0.3]}  # 2.8 m away: the arm reaches 1.44 m
    return d


@pytest.mark.parametrize("solver", BOUNDED)
def test_target_outside_workspace(solver):
    d = far_target(circle_dict(1.0))
    sc, trace = run(d, solver)
    row = check_contract(sc, trace, solver)
    if solver in QP:
        # stretched out, the equality misses the box: infeasible steps, each one a fallback
        assert row["infeasible_steps"] > 100
        assert row["fallback_steps"] >= row["infeasible_steps"]
    else:
        assert row["failures"] > 0  # the network never reports a converged solve here


def test_target_outside_workspace_pjmi():
    check_pjmi(far_target(circle_dict(1.0)))


def joint_limit_target(d: dict) -> dict:
    d["path"] = {"type": "points", "points": [[-0.1, -0.6, 0.094], [0.5, -0.3, 0.094]],
                 "times": [0.0, 0.3]}
    d["robot"]["theta_min"] = [-0.3] + [-2.0] * 6  # joint 1 cannot turn towards the target
    d["robot"]["theta_max"] = [0.3] + [2.0] * 6
    return d


@pytest.mark.parametrize("solver", BOUNDED)
def test_target_drives_joint_into_limit(solver):
    d = joint_limit_target(circle_dict(1.0))
    sc, trace = run(d, solver)
    row = check_contract(sc, trace, solver)
    th1 = trace["theta_1"].to_numpy()
    assert th1.max() > 0.3 - 5e-3 or th1.min() < -0.3 + 5e-3  # the limit is reached ...
    assert row["max_angle_violation_rad"] <= TOL            # ... and kept
    if solver in QP:
        assert row["fallback_steps"] > 0


def test_target_drives_joint_into_limit_pjmi():
    check_pjmi(joint_limit_target(circle_dict(1.0)))


def singular_start(d: dict) -> dict:
    # θ0 = 0: the arm straight up, joints 1, 3, 5, 7 on the vertical axis and joints 2, 4, 6
    # parallel: J has rank 3 and no vertical velocity at all (its z row is 0), so the
    # admittance's push towards the surface (1.35 m below) is out of J's range: the first
    # steps are infeasible.
    d["robot"]["theta0"] = [0.0] * 7
    return d


def test_singular_start_is_singular():
    from forceqp.robots import IiwaKinematics

    J = IiwaKinematics().jacobian(np.zeros(7), np.array([0.36, 0.42, 0.40, 0.26]))
    assert np.linalg.matrix_rank(J, tol=1e-9) == 3
    assert np.linalg.matrix_rank(J[:3], tol=1e-9) == 1
    assert np.allclose(J[2], 0.0, atol=1e-12)


@pytest.mark.parametrize("solver", BOUNDED)
def test_singular_start(solver):
    d = singular_start(circle_dict(0.5))
    # (ProxQP's own iteration caps let this first, exactly singular and infeasible step run
    # for ~45 s; the proxqp backend caps them — see forceqp.solvers.proxqp.)
    sc, trace = run(d, solver, None)
    row = check_contract(sc, trace, solver)
    if solver in QP:
        assert trace["status"].iloc[0] != "optimal" and trace["fallback"].iloc[0] == 1
        assert row["fallback_steps"] > 0


def test_singular_start_pjmi():
    check_pjmi(singular_start(circle_dict(0.5)))
