"""Acceleration-level bounds (forceqp.control.bounds.acceleration_box): against a numpy twin of
the rules, never empty, the escape box wins a conflict, the viability bound is exactly the
velocity from which a joint held over dt and then braked at ā stops at its limit; and in the
closed loop: no applied command changes faster than ā, a joint driven at its limit with
"viable" stays inside it, bounds without limits are an error."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import forceqp
from forceqp.control.bounds import acceleration_box, escape_velocity_bounds
from forceqp.scenario import load_scenario


def _twin(omega_prev, a, dt, viable, theta, tmin, tmax, alpha, lb, ub):
    """numpy twin of the module docstring's rules (independent code)."""
    lb, ub = lb.copy(), ub.copy()
    if viable:
        c = a / alpha
        dstar = c / alpha
        with np.errstate(invalid="ignore"):
            dhi, dlo = tmax - theta, theta - tmin
            vhi = -a * dt + np.sqrt((a * dt) ** 2 + 2 * a * dhi - c * c)
            vlo = a * dt - np.sqrt((a * dt) ** 2 + 2 * a * dlo - c * c)
        vhi = np.where(np.isfinite(tmax) & (dhi > dstar), vhi, np.inf)
        vlo = np.where(np.isfinite(tmin) & (dlo > dstar), vlo, -np.inf)
        hi = np.clip(vhi, lb, ub)  # inside [lb, ub]: the bound; below lb: lb; above ub: ub
        lo = np.clip(vlo, lb, hi)
        lb, ub = lo, hi
    alo, ahi = omega_prev - a * dt, omega_prev + a * dt
    lo = np.where(alo > ub, ub, np.where(ahi < lb, lb, np.maximum(lb, alo)))
    hi = np.where(alo > ub, ub, np.where(ahi < lb, lb, np.minimum(ub, ahi)))
    return lo, hi


@pytest.mark.parametrize("viable", [False, True])
def test_against_the_numpy_twin_and_never_empty(viable):
    rng = np.random.default_rng(5)
    n, dt = 7, 0.001
    tmin, tmax = np.full(n, -2.0), np.full(n, 2.0)
    tmin[3], tmax[3] = -np.inf, np.inf  # a continuous joint
    for _ in range(2000):
        theta = rng.uniform(-2.05, 2.05, n)
        a = rng.uniform(1.0, 30.0, n)
        lb, ub = escape_velocity_bounds(theta, tmin, tmax, np.full(n, -2.0), np.full(n, 2.0), 8.0)
        omega_prev = rng.uniform(-2.5, 2.5, n)
        lo, hi = lb.copy(), ub.copy()
        acceleration_box(omega_prev, a, dt, viable, theta, tmin, tmax, 8.0, lo, hi)
        tl, th = _twin(omega_prev, a, dt, viable, theta, tmin, tmax, 8.0, lb, ub)
        assert np.array_equal(lo, tl) and np.array_equal(hi, th)
        assert np.all(lo <= hi)
        assert np.all(lo >= lb) and np.all(hi <= ub)  # the escape box is never left
        inside = (omega_prev - a * dt <= hi) & (omega_prev + a * dt >= lo)
        # where the result is not a point forced by the escape box, it respects ā
        free = lo < hi
        assert np.all(np.abs(hi[free] - omega_prev[free]) <= a[free] * dt * (1 + 1e-12) + 1e-15)
        assert inside[free].all()


def test_conflict_takes_the_escape_box_point_nearest_the_acceleration_interval():
    lb, ub = np.array([0.5]), np.array([1.0])  # the escape box demands ω ≥ 0.5
    lo, hi = lb.copy(), ub.copy()
    acceleration_box(np.array([0.0]), np.array([10.0]), 0.001, False, np.zeros(1),
                     np.array([-2.0]), np.array([2.0]), 8.0, lo, hi)
    assert lo[0] == hi[0] == 0.5


@pytest.mark.parametrize("alpha", [8.0, 1e9])
def test_viability_bound_brakes_onto_the_escape_edge_in_discrete_time(alpha):
    """At ω = the bound, holding it over dt and then braking at ā reaches the escape box's edge
    at d* = ā/α² with speed c = ā/α (for α → ∞: stops at θ_max)."""
    a, dt, tmax = 7.5, 0.001, 1.7628
    c, dstar = a / alpha, a / alpha**2
    for theta in (0.0, 1.0, 1.5, 1.6):
        lo, hi = np.array([-10.0]), np.array([10.0])
        # ω_prev far above: the acceleration interval misses, the box collapses to its top
        acceleration_box(np.array([10.0]), np.array([a]), dt, True, np.array([theta]),
                         np.array([-1.7628]), np.array([tmax]), alpha, lo, hi)
        w = hi[0]
        assert lo[0] == w
        d_after = tmax - theta - w * dt
        assert d_after - (w * w - c * c) / (2 * a) == pytest.approx(dstar, abs=1e-12)
        assert w <= math.sqrt(2 * a * (tmax - theta)) + 1e-15  # tighter than continuous time
        assert w < alpha * (tmax - theta)  # the escape box is not the active bound here


def _panda_box(mode: str, duration: float = 0.6):
    sc = load_scenario("panda-circle-kinetic").with_overrides(duration=duration)
    return dataclasses.replace(sc, controller=dataclasses.replace(
        sc.controller, objective="velocity", acceleration_bounds=mode))


@pytest.mark.parametrize("solver", ["qpsolvers:daqp", "osqp", "proxqp"])
def test_closed_loop_box_never_exceeds_the_published_limits(solver):
    sc = _panda_box("box")
    tr = forceqp.simulate(sc, solver=solver)
    omega = tr[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    acc = np.abs(np.diff(omega, axis=0, prepend=np.zeros((1, 7)))) / sc.dt
    limits = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
    assert np.array_equal(sc.robot.acceleration_limits, limits)  # Franka's datasheet, shipped
    assert np.all(acc <= limits * (1 + 1e-9))
    free = forceqp.simulate(_panda_box("none"), solver=solver)
    free_omega = free[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    assert (np.abs(np.diff(free_omega, axis=0)) / sc.dt).max() > 100.0  # the bound did act


def test_viable_keeps_a_joint_driven_at_its_limit_inside():
    """One joint commanded at the top of its box every step, from rest, toward θ_max: with
    "viable" it never passes θ_max and never changes ω by more than ā dt; with "box" alone the
    escape box (rate α) closes faster than ā allows near the limit and wins (the escape box is
    the safety constraint), so some step exceeds ā — what the viability bound prevents."""
    from forceqp.control.bounds import ACCELERATION_BOUNDS

    assert ACCELERATION_BOUNDS == ("none", "box", "viable")
    dt, a, alpha = 0.001, np.array([5.0]), 8.0
    tmin, tmax = np.array([-2.0]), np.array([2.0])
    vmin, vmax = np.array([-2.0]), np.array([2.0])
    out = {}
    for viable in (False, True):
        theta, prev = np.array([0.0]), np.zeros(1)
        peak, worst = 0.0, -np.inf
        for _ in range(4000):
            lb, ub = escape_velocity_bounds(theta, tmin, tmax, vmin, vmax, alpha)
            acceleration_box(prev, a, dt, viable, theta, tmin, tmax, alpha, lb, ub)
            w = ub.copy()
            peak = max(peak, float(abs(w[0] - prev[0])) / dt)
            theta = theta + dt * w
            worst = max(worst, float(theta[0] - tmax[0]))
            prev = w
        out[viable] = (peak, worst, float(theta[0]))
    assert out[True][0] <= 5.0 * (1 + 1e-9)
    assert out[True][1] <= 1e-12
    assert out[True][2] > 1.99  # it does get to the limit
    assert out[False][0] > 5.0 * 1.5


def test_bounds_without_limits_are_a_scenario_error():
    from forceqp.errors import ScenarioError
    from forceqp.scenario import scenario_from_dict
    import tomllib
    from importlib import resources

    text = resources.files("forceqp.scenario.shipped").joinpath("iiwa14-circle.toml").read_text()
    doc = tomllib.loads(text)
    doc["controller"]["acceleration_bounds"] = "box"
    with pytest.raises(ScenarioError, match="controller.acceleration_bounds.*iiwa14.*has none"):
        scenario_from_dict(doc)
    doc["robot"]["acceleration_limits"] = [10.0] * 6
    with pytest.raises(ScenarioError, match="robot.acceleration_limits.*7 entries"):
        scenario_from_dict(doc)
    doc["robot"]["acceleration_limits"] = [10.0] * 6 + [-1.0]
    with pytest.raises(ScenarioError, match="robot.acceleration_limits.*> 0"):
        scenario_from_dict(doc)
    doc["robot"]["acceleration_limits"] = [10.0] * 7
    assert np.array_equal(scenario_from_dict(doc).robot.acceleration_limits, np.full(7, 10.0))
    doc["controller"]["acceleration_bounds"] = "boxed"
    with pytest.raises(ScenarioError, match="'none', 'box', 'viable'"):
        scenario_from_dict(doc)
