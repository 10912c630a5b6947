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
def full_runs():
    """The three tracking scenarios over their full shipped durations, with the reference."""
    return {name: forceqp.simulate(name, solver="reference") for name in ("circle", "rhodonea", "fixed-points")}


@pytest.fixture(scope="module")
def circle_run(full_runs):
    return full_runs["circle"]


# Thresholds sit within ~3x of what the run measures (measured value in the comment), so a
# tracking 10x worse fails. Measured with `forceqp run NAME --solver reference` on this loop.
#: max tangential error after the settle time (m)
TANGENTIAL_MAX = {"circle": 1.5e-5,     # measured 5.2e-6
                  "rhodonea": 1.5e-5}   # measured 4.4e-6


@pytest.mark.parametrize("name", ["circle", "rhodonea"])
def test_curve_tracking_after_settle(name, full_runs):
    sc = load_scenario(name)
    trace = full_runs[name]
    assert len(trace) == round(sc.duration / sc.dt)
    steady = trace["t"].to_numpy() >= sc.settle_time
    err = tangential_error(trace, sc)
    assert err[steady].max() < TANGENTIAL_MAX[name]
    assert np.all(trace["kp_hat"] > 0) and np.all(trace["kd_hat"] > 0)
    assert trace["kp_hat"].max() <= sc.controller.stiffness_range[1]
    assert np.all(np.isfinite(trace[["kp_hat", "kd_hat", "a_hat_1", "a_hat_2", "a_hat_3", "a_hat_4"]]))
    assert_no_limit_violation(trace)


def test_fixed_points_reach_each_target_within_one_second(full_runs):
    """Both targets' windows, 1 s after each switch to the next switch (or the end)."""
    sc = load_scenario("fixed-points")
    trace = full_runs["fixed-points"]
    t = trace["t"].to_numpy()
    err = tangential_error(trace, sc)
    # measured: 1.1e-5 m in [1, 5) s, 2.7e-5 m in [6, 10) s
    for (start, end), limit in (((0.0, 5.0), 3.5e-5), ((5.0, 10.0), 8e-5)):
        seg = (t >= start + 1.0) & (t < end)
        assert seg.sum() > 3000
        assert err[seg].max() < limit, (start, err[seg].max())
    assert_no_limit_violation(trace)


def test_force_error_shrinks_over_the_run(full_runs):
    """K̂p converges slowly (NOTES.md: rate Γ₁s² ≈ 0.09/s), so the force error decays slowly.

    Mean |F − F_d| over one second on `circle`: measured 1.71 N at [2, 3) s, 0.87 N at
    [9, 10) s, 0.37 N at [19, 20) s; on `rhodonea` 0.13 N at [29, 30) s.
    """
    for name, windows in (("circle", ((2.0, 1.71), (9.0, 0.87), (19.0, 0.37))),
                          ("rhodonea", ((29.0, 0.13),))):
        tr = full_runs[name]
        t = tr["t"].to_numpy()
        ferr = np.abs(tr["force_true_n"] - tr["force_d_n"]).to_numpy()
        for start, measured in windows:
            mean = ferr[(t >= start) & (t < start + 1.0)].mean()
            assert measured / 3.0 < mean < 3.0 * measured, (name, start, mean)
    circle = full_runs["circle"]
    t = circle["t"].to_numpy()
    kp = circle["kp_hat"].to_numpy()
    # K̂p moves towards the true 5000 N/m from its 4500 start (measured 4914 at 20 s)
    assert 4850.0 < kp[-1] <= 5000.0 and kp[-1] > kp[np.searchsorted(t, 2.0)] > 4500.0


def test_trace_columns_and_causality(circle_run):
    from forceqp.loop.recorder import COLUMNS

    assert tuple(circle_run.columns) == COLUMNS
    tr = circle_run.iloc[:50]
    # θ_{k+1} = θ_k + dt ω_k
    th = tr[TH].to_numpy()
    w = tr[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    np.testing.assert_allclose(th[1:], th[:-1] + 0.001 * w[:-1], atol=1e-15)
    assert circle_run["force_true_n"].iloc[0] == 0.0  # starts 16 mm above the plane
    assert set(circle_run["status"].unique()) <= {"optimal", "infeasible", "inaccurate",
                                                   "iteration_limit", "error"}


def test_tilted_plane_circle():
    """A plane tilted by 0.2 rad about x: contact along its normal, tracking in its plane."""
    import dataclasses

    from forceqp.scenario import SurfaceSpec
    from forceqp.control.trajectory import CirclePath

    base = load_scenario("circle")
    phi = 0.2
    n = np.array([0.0, np.sin(phi), np.cos(phi)])
    p0 = np.array([-0.1, -0.6, 0.094])
    surface = SurfaceSpec(p0, n, 5000.0, 20.0, 5000.0, 20.0)
    v = np.array([0.0, -np.cos(phi), np.sin(phi)])  # in the plane, ⟂ u
    path = CirclePath(center=p0, radius=0.05, omega=0.5, u=np.array([1.0, 0, 0]), v=v)
    sc = dataclasses.replace(base, surface=surface, path=path, duration=4.0)
    trace = forceqp.simulate(sc, solver="reference")
    steady = trace["t"].to_numpy() >= 2.0
    assert tangential_error(trace, sc)[steady].max() < 1e-3
    ferr = np.abs(trace["force_true_n"] - trace["force_d_n"]).to_numpy()[steady]
    assert ferr.max() < 2e-4  # measured 4.3e-5 N
    assert trace["force_true_n"].to_numpy()[steady].min() > 19.99  # measured 19.99998 N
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
