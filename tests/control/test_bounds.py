"""The escape-velocity box of §3.3.1 and its clamp on overshoot."""

import numpy as np

from forceqp.control.bounds import escape_velocity_bounds

LIM = np.full(7, 2.0)


def box(theta, alpha=8.0, dmin=-LIM, dmax=LIM):
    return escape_velocity_bounds(np.asarray(theta, float), -LIM, LIM, dmin, dmax, alpha)


def test_formula_inside_limits():
    rng = np.random.default_rng(0)
    for _ in range(200):
        th = rng.uniform(-2, 2, 7)
        lb, ub = box(th)
        np.testing.assert_allclose(lb, np.maximum(8.0 * (-2 - th), -2.0))
        np.testing.assert_allclose(ub, np.minimum(8.0 * (2 - th), 2.0))
        assert np.all(lb <= 0) and np.all(ub >= 0)


def test_near_limit_box_shrinks_to_escape_velocity():
    th = np.zeros(7)
    th[5] = 1.95
    lb, ub = box(th)
    assert np.isclose(ub[5], 8.0 * 0.05) and lb[5] == -2.0


def test_overshoot_never_gives_empty_box_and_moves_joint_back():
    for over in (1e-9, 0.1, 0.25, 0.3, 1.0, 5.0):
        th = np.zeros(7)
        th[3] = 2.0 + over
        th[1] = -2.0 - over
        lb, ub = box(th)
        assert np.all(lb <= ub)
        assert ub[3] < 0 and lb[1] > 0  # both joints are driven back into range
        assert lb[3] >= -2.0 and ub[1] <= 2.0  # within the velocity limits


def test_outputs_written_in_place():
    lb, ub = np.empty(7), np.empty(7)
    out = escape_velocity_bounds(np.zeros(7), -LIM, LIM, -LIM, LIM, 8.0, lb, ub)
    assert out[0] is lb and out[1] is ub
