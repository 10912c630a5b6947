"""Property tests (Hypothesis, derandomized, bounded example counts, shrinking) of compiled
kernels against numpy twins written from their docstrings: the escape-velocity box
(:func:`forceqp.control.bounds.escape_box`, §3.3.1 with the overshoot clamp) and the residual
function (:func:`forceqp.solvers.residual.residuals`: ‖Ax − b‖∞ and max(0, lb − x, x − ub)∞)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from forceqp.control.bounds import escape_box, escape_velocity_bounds
from forceqp.solvers.residual import box_gap, residuals

SETTINGS = settings(derandomize=True, deadline=None, database=None, max_examples=200,
                    suppress_health_check=[HealthCheck.too_slow])

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


def numpy_box(theta, tmin, tmax, vmin, vmax, alpha):
    """The module docstring of control/bounds, vectorised: the raw box, and where it is empty
    lb = ub = clip(α (clip(θ, θ_min, θ_max) − θ), θ̇_min, θ̇_max)."""
    lo = np.maximum(alpha * (tmin - theta), vmin)
    hi = np.minimum(alpha * (tmax - theta), vmax)
    empty = lo > hi
    back = np.clip(alpha * (np.clip(theta, tmin, tmax) - theta), vmin, vmax)
    return np.where(empty, back, lo), np.where(empty, back, hi)


@st.composite
def limits(draw):
    n = draw(st.integers(1, 8))
    vec = hnp.arrays(float, n, elements=finite)
    theta = draw(vec)
    c, half = draw(vec), np.abs(draw(vec)) + draw(st.sampled_from([0.0, 1e-3, 0.5]))
    vc, vhalf = draw(hnp.arrays(float, n, elements=st.floats(-1.0, 1.0))), np.abs(draw(vec))
    alpha = draw(st.floats(0.1, 50.0))
    return theta, c - half, c + half, vc - vhalf, vc + vhalf, alpha


@SETTINGS
@given(limits())
def test_escape_box_equals_its_numpy_twin(case):
    theta, tmin, tmax, vmin, vmax, alpha = case
    lb, ub = np.full(theta.size, np.nan), np.full(theta.size, np.nan)
    escape_box(theta, tmin, tmax, vmin, vmax, alpha, lb, ub)
    elb, eub = numpy_box(theta, tmin, tmax, vmin, vmax, alpha)
    np.testing.assert_array_equal(lb, elb)
    np.testing.assert_array_equal(ub, eub)
    assert np.all(lb <= ub)  # never empty
    # within the velocity limits, and 0 inside the box whenever θ is inside its range
    assert np.all(lb >= vmin) and np.all(ub <= vmax)
    inside = (theta >= tmin) & (theta <= tmax) & (vmin <= 0) & (vmax >= 0)
    assert np.all(lb[inside] <= 0.0) and np.all(ub[inside] >= 0.0)
    # the allocating wrapper is the same kernel
    wl, wu = escape_velocity_bounds(theta, tmin, tmax, vmin, vmax, alpha)
    np.testing.assert_array_equal(wl, lb)
    np.testing.assert_array_equal(wu, ub)


@st.composite
def residual_case(draw):
    m, n = draw(st.integers(1, 6)), draw(st.integers(1, 9))
    A = draw(hnp.arrays(float, (m, n), elements=finite))
    b = draw(hnp.arrays(float, m, elements=finite))
    x = draw(hnp.arrays(float, n, elements=finite))
    lo = draw(hnp.arrays(float, n, elements=finite))
    width = np.abs(draw(hnp.arrays(float, n, elements=finite)))
    return A, b, lo, lo + width, x


@SETTINGS
@given(residual_case())
def test_residuals_equal_numpy(case):
    A, b, lb, ub, x = case
    eq, box = residuals(A, b, lb, ub, x)
    # the twin: numpy's matrix product (summed in another order: a few ulps of the row sums)
    scale = (np.abs(A) @ np.abs(x) + np.abs(b)).max()
    assert abs(eq - np.abs(A @ x - b).max()) <= 1e-13 * max(scale, 1.0)
    assert box == max(0.0, float(np.max(lb - x)), float(np.max(x - ub)))
    assert box_gap(lb, ub, x) == box
    # inside the box: no violation; moved out by d on one entry: a violation of exactly d
    inside = np.clip(x, lb, ub)
    assert residuals(A, b, lb, ub, inside)[1] == 0.0
    out = inside.copy()
    out[0] = ub[0] + 0.25
    assert residuals(A, b, lb, ub, out)[1] == np.float64(ub[0] + 0.25) - ub[0]


@SETTINGS
@given(residual_case(), st.integers(0, 8), st.sampled_from([np.nan, np.inf, -np.inf]))
def test_residuals_of_a_non_finite_x_are_infinite(case, k, bad):
    A, b, lb, ub, x = case
    x = x.copy()
    x[k % x.size] = bad
    assert residuals(A, b, lb, ub, x) == (np.inf, np.inf)
