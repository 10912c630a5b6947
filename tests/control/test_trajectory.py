"""Paths and force profiles of §3.4: formulas, derivatives, target switching."""

import numpy as np

from forceqp.scenario import load_scenario


def fd_velocity(path, t, h=1e-6):
    return (path.position(t + h) - path.position(t - h)) / (2 * h)


def test_circle_matches_chapter(circle):
    path = circle.path
    for t in np.linspace(0, 20, 41):
        want = [-0.1 + 0.1 * np.cos(0.5 * t), -0.6 - 0.1 * np.sin(0.5 * t), 0.094]
        np.testing.assert_allclose(path.position(t), want, atol=1e-15)
        np.testing.assert_allclose(path.velocity(t), fd_velocity(path, t), atol=1e-8)


def test_rhodonea_matches_chapter():
    path = load_scenario("rhodonea").path
    for t in np.linspace(0, 30, 61):
        want = [0.1 * np.sin(0.4 * t) * np.cos(0.2 * t),
                0.15 * np.sin(0.4 * t) * np.sin(0.2 * t) - 0.6, 0.094]
        np.testing.assert_allclose(path.position(t), want, atol=1e-15)
        np.testing.assert_allclose(path.velocity(t), fd_velocity(path, t), atol=1e-8)


def test_points_switch_at_times():
    path = load_scenario("fixed-points").path
    np.testing.assert_allclose(path.position(4.999), [0.2, -0.6, 0.094])
    np.testing.assert_allclose(path.position(5.0), [0.2, -0.4, 0.094])
    np.testing.assert_allclose(path.velocity(7.0), 0.0)


def test_force_profiles(circle):
    assert circle.force(3.0) == 20.0
    f = load_scenario("rhodonea").force
    assert np.isclose(f(2.0), 20 + 5 * np.sin(0.4))
