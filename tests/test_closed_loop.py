"""Closed-loop claims of the core issue, with the exact reference backend in the loop."""

import numpy as np
import pytest

import forceqp
from forceqp.scenario import load_scenario

TH = [f"theta_{i}" for i in range(1, 8)]


def tangential_error(trace, scenario):
    n = scenario.surface.normal
    d = trace[["x", "y", "z"]].to_numpy() - trace[["x_d", "y_d", "z_d"]].to_numpy()
    d -= np.outer(d @ n, n)
    return np.linalg.norm(d, axis=1)


def assert_no_limit_violation(trace):
    assert trace["angle_violation"].max() <= 1e-9
    assert trace["velocity_violation"].max() <= 1e-9
    assert not trace.attrs["diverged"]


@pytest.fixture(scope="module")
def circle_10s():
    return forceqp.simulate("circle", solver="reference", duration=10.0)


@pytest.mark.parametrize("name", ["circle", "rhodonea"])
def test_curve_tracking_after_settle(name, circle_10s):
    sc = load_scenario(name)
    trace = circle_10s if name == "circle" else forceqp.simulate(name, solver="reference", duration=6.0)
    assert len(trace) == int(round((10.0 if name == "circle" else 6.0) / sc.dt))
    steady = trace["t"].to_numpy() >= sc.settle_time
    err = tangential_error(trace, sc)
    assert err[steady].max() < 1e-3
    assert np.all(trace["kp_hat"] > 0) and np.all(trace["kd_hat"] > 0)
    assert trace["kp_hat"].max() <= sc.controller.stiffness_range[1]
    assert np.all(np.isfinite(trace[["kp_hat", "kd_hat", "a_hat_1", "a_hat_2", "a_hat_3", "a_hat_4"]]))
    assert_no_limit_violation(trace)


def test_fixed_points_reach_each_target_within_one_second():
    sc = load_scenario("fixed-points")
    trace = forceqp.simulate(sc, solver="reference", duration=7.0)
    t = trace["t"].to_numpy()
    err = tangential_error(trace, sc)
    for start, end in ((0.0, 5.0), (5.0, 7.0)):
        seg = (t >= start + 1.0) & (t < end)
        assert err[seg].max() < 5e-3, (start, err[seg].max())
    assert_no_limit_violation(trace)


def test_force_error_shrinks_over_the_run(circle_10s):
    """K̂p converges slowly (NOTES.md: rate Γ₁s² ≈ 0.09/s), so the force error decays slowly.

    Seen with this loop on `circle` (mean |F − F_d| over one second): 1.7 N at 2 s, 0.8 N at
    10 s, 0.37 N at 19 s — an exponential decay at ≈ 0.095/s.
    """
    t = circle_10s["t"].to_numpy()
    ferr = np.abs(circle_10s["force_true_n"] - circle_10s["force_d_n"]).to_numpy()
    early = ferr[(t >= 2.0) & (t < 3.0)].mean()
    late = ferr[(t >= 9.0) & (t < 10.0)].mean()
    assert late < 0.85 * early
    # and K̂p moves towards the true 5000 N/m from its 4500 start
    kp = circle_10s["kp_hat"].to_numpy()
    assert kp[-1] > kp[np.searchsorted(t, 2.0)] > 4500.0


def test_trace_columns_and_causality(circle_10s):
    from forceqp.trace import COLUMNS

    assert tuple(circle_10s.columns) == COLUMNS
    tr = circle_10s.iloc[:50]
    # θ_{k+1} = θ_k + dt ω_k
    th = tr[TH].to_numpy()
    w = tr[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    np.testing.assert_allclose(th[1:], th[:-1] + 0.001 * w[:-1], atol=1e-15)
    assert circle_10s["force_true_n"].iloc[0] == 0.0  # starts 16 mm above the plane
    assert set(circle_10s["status"].unique()) <= {"optimal", "infeasible", "inaccurate",
                                                   "iteration_limit", "error"}


def test_tilted_plane_circle():
    """A plane tilted by 0.2 rad about x: contact along its normal, tracking in its plane."""
    import dataclasses

    from forceqp.scenario import PathSpec, SurfaceSpec

    base = load_scenario("circle")
    phi = 0.2
    n = np.array([0.0, np.sin(phi), np.cos(phi)])
    p0 = np.array([-0.1, -0.6, 0.094])
    surface = SurfaceSpec(p0, n, 5000.0, 20.0, 5000.0, 20.0)
    v = np.array([0.0, -np.cos(phi), np.sin(phi)])  # in the plane, ⟂ u
    path = PathSpec("circle", {"center": p0, "radius": 0.05, "omega": 0.5,
                               "u": np.array([1.0, 0, 0]), "v": v})
    sc = dataclasses.replace(base, surface=surface, path=path, duration=4.0)
    trace = forceqp.simulate(sc, solver="reference")
    steady = trace["t"].to_numpy() >= 2.0
    assert tangential_error(trace, sc)[steady].max() < 1e-3
    ferr = np.abs(trace["force_true_n"] - trace["force_d_n"]).to_numpy()[steady]
    assert ferr.max() < 3.0 and trace["force_true_n"].to_numpy()[steady].min() > 15.0
    assert_no_limit_violation(trace)


def test_printed_eta_with_the_rnn_drives_kd_to_its_floor_not_below():
    """NOTES.md: with the chapter's printed η (commanded rate) and the lagging RNN, K̂d is
    driven towards 0 after contact; the projection keeps it at its range floor and the run
    goes on (the measured η, the default, keeps K̂d in a sane band)."""
    import dataclasses

    base = load_scenario("circle")
    printed = dataclasses.replace(base, duration=2.0,
                                  controller=dataclasses.replace(base.controller, eta="printed"))
    tr = forceqp.simulate(printed, solver="rnn")
    floor = base.controller.damping_range[0]
    assert not tr.attrs["diverged"] and len(tr) == 2000
    assert tr["kd_hat"].min() == floor
    assert np.isfinite(tr["force_true_n"]).all()
    measured = forceqp.simulate(base, solver="rnn", duration=2.0)
    assert measured["kd_hat"].min() > 5.0
