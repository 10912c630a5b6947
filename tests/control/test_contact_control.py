"""The controller's side of contact (issue 21): the path projected onto a curved believed
surface, the velocity carried to the tool's depth, the normal estimated from the force with
the friction removed, the guarded approach's states, ramp and rate limit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forceqp.control.admittance import AdmittanceReference
from forceqp.control.recovery import APPROACH, CONTACT, LANDING, SEARCH, ContactRecovery
from forceqp.control.surface import BelievedSurface
from forceqp.control.trajectory import CirclePath, PointsPath, ProjectedPath
from forceqp.plants.contact import SurfaceGeometry

DT = 1e-3
SPHERE = SurfaceGeometry("sphere", center=[0.5, -0.1, 0.03], radius=0.25)
CYL = SurfaceGeometry("cylinder", center=[0.4, 0.0, 0.3], radius=0.2, axis=[0.0, 1.0, 0.0])


def test_circle_around_the_spheres_axis_is_a_circle_of_latitude():
    c = SPHERE.center
    circle = CirclePath(center=c + [0, 0, 0.25], radius=0.1, omega=0.5, u=np.array([1.0, 0, 0]),
                        v=np.array([0, 1.0, 0]))
    path = ProjectedPath(circle, SPHERE)
    x, v = np.zeros(3), np.zeros(3)
    lat = math.atan2(0.1, 0.25)  # the ray through the planar circle
    for t in np.linspace(0.0, 12.0, 37):
        path.evaluate(t, x, v)
        assert np.linalg.norm(x - c) == pytest.approx(0.25, abs=1e-15)
        assert x[2] - c[2] == pytest.approx(0.25 * math.cos(lat), abs=1e-15)
        assert math.hypot(x[0] - c[0], x[1] - c[1]) == pytest.approx(0.25 * math.sin(lat), abs=1e-15)
        # the velocity is the projection's derivative (central difference)
        h = 1e-6
        fd = (path.position(t + h) - path.position(t - h)) / (2 * h)
        assert np.allclose(v, fd, atol=1e-9)
        assert np.linalg.norm(v) == pytest.approx(0.5 * 0.25 * math.sin(lat), rel=1e-12)


@pytest.mark.parametrize("base", [
    CirclePath(center=np.array([0.4, 0.0, 0.5]), radius=0.1, omega=0.7, u=np.array([-1.0, 0, 0]),
               v=np.array([0, 0.6, 0.8])),
])
def test_cylinder_projection_velocity_is_its_derivative(base):
    path = ProjectedPath(base, CYL)
    x, v = np.zeros(3), np.zeros(3)
    for t in np.linspace(0.0, 9.0, 25):
        path.evaluate(t, x, v)
        assert abs(CYL.penetration(x)) < 1e-15
        h = 1e-6
        fd = (path.position(t + h) - path.position(t - h)) / (2 * h)
        assert np.allclose(v, fd, atol=1e-9)


def test_points_are_projected_and_keep_their_segments():
    pts = PointsPath(points=np.array([[0.5, -0.1, 0.4], [0.6, 0.0, 0.35]]), times=np.array([0.0, 1.0]))
    path = ProjectedPath(pts, SPHERE)
    assert np.array_equal(path.segment_starts(), [0.0, 1.0])
    for t in (0.5, 1.5):
        x = path.position(t)
        assert abs(SPHERE.penetration(x)) < 1e-15
        assert np.array_equal(path.velocity(t), np.zeros(3))


def test_transport_scales_the_velocity_to_the_tools_depth():
    b = BelievedSurface(CYL)
    v = np.array([0.03, 0.02, -0.01])
    out = v.copy()
    b.transport(out, 0.004)  # 4 mm inside: the part about the axis scaled by 0.196/0.2
    a = CYL.axis
    assert np.allclose(out, a * (a @ v) + 0.98 * (v - a * (a @ v)), atol=1e-17)
    plane = BelievedSurface(SurfaceGeometry("plane", [0, 0, 0], [0, 0, 1.0]))
    out = v.copy()
    plane.transport(out, 0.004)
    assert np.array_equal(out, v)


def _sliding_reading(n, t, F=20.0, mu=0.3, speed=0.05, v_normal=0.0):
    """f = F n − μF t (friction against the sliding direction t), ẋ = speed t + v_n n."""
    return F * n - mu * F * t, speed * t + v_normal * n


def test_force_estimate_removes_the_friction_and_converges_to_the_true_normal():
    b = BelievedSurface(SPHERE, "force", filter_time=0.02)
    n_true = np.array([0.2, 0.3, 0.932737905308881])
    n_true /= np.linalg.norm(n_true)
    t = np.cross(n_true, [1.0, 0, 0])
    t /= np.linalg.norm(t)
    f, xdot = _sliding_reading(n_true, t)
    x = SPHERE.center + 0.25 * np.array([0.0, 0.0, 1.0])  # the model's normal is (0, 0, 1)
    b.update(x, xdot, f, True, 5.0, DT)
    assert math.degrees(math.acos(min(1.0, b.n_hat @ [0, 0, 1.0]))) < 1.0  # starts at the model
    for _ in range(1000):
        b.update(x, xdot, f, True, 5.0, DT)
    assert np.allclose(b.n_hat, n_true, atol=1e-12)
    raw = f / np.linalg.norm(f)
    assert math.degrees(math.acos(raw @ n_true)) > 16.0  # the friction tilt the removal undid


def test_force_estimate_skips_normal_motion_and_readings_without_contact():
    b = BelievedSurface(SPHERE, "force", filter_time=0.02)
    x = SPHERE.center + 0.25 * np.array([0.0, 0.0, 1.0])
    n_true = np.array([0.0, math.sin(0.1), math.cos(0.1)])
    t = np.array([1.0, 0.0, 0.0])
    f, xdot = _sliding_reading(n_true, t, v_normal=-0.02)  # pressing in: no sliding direction
    for _ in range(200):
        b.update(x, xdot, f, True, 5.0, DT, normal_rate=0.02)
    assert np.array_equal(b.n_hat, [0, 0, 1.0])
    b.update(x, xdot, np.full(3, np.nan), True, 5.0, DT)  # a dropout changes nothing
    assert np.array_equal(b.n_hat, [0, 0, 1.0])
    f, xdot = _sliding_reading(n_true, t)
    for _ in range(300):
        b.update(x, xdot, f, True, 5.0, DT)
    assert np.allclose(b.n_hat, n_true, atol=1e-6)
    b.update(x, xdot, f, False, 5.0, DT)  # out of contact: the model's normal again
    assert np.array_equal(b.n_hat, [0, 0, 1.0])
    with pytest.raises(ValueError, match="normal_estimation"):
        BelievedSurface(SPHERE, "vision")


def test_guarded_states_ramp_and_rate_limit():
    rec = ContactRecovery(timeout_s=0.2, search_speed=0.05, approach_speed=0.05, ramp_time=0.2)
    fd = 20.0
    assert rec.state == APPROACH and rec.rate_limit == 0.05
    assert rec.force_reference(fd) == fd
    rec.update(0.0, fd, -0.01, DT)
    rec.update(6.0, fd, 0.001, DT)  # above F_c = 5 N: landing from 6 N
    assert rec.state == LANDING and rec.rate_limit == 0.05
    assert rec.force_reference(fd) == 6.0
    for k in range(1, 100):
        rec.update(8.0, fd, 0.001, DT)
    assert rec.force_reference(fd) == pytest.approx(6.0 + 14.0 * 99 / 200, rel=1e-12)
    for _ in range(101):
        rec.update(20.0, fd, 0.004, DT)
    assert rec.state == CONTACT and rec.rate_limit == math.inf and rec.force_reference(fd) == fd
    for _ in range(201):  # lost: search, and the return lands again
        rec.update(0.0, fd, 0.004, DT)
    assert rec.state == SEARCH
    assert rec.update(7.0, fd, 0.0, DT) is True and rec.state == LANDING
    assert LANDING == 3


def test_unguarded_never_lands_and_has_no_limit():
    rec = ContactRecovery(timeout_s=0.2, search_speed=0.05)
    rec.update(6.0, 20.0, 0.001, DT)
    assert rec.state == CONTACT and rec.rate_limit == math.inf and rec.force_reference(20.0) == 20.0


def test_admittance_rate_limit_clips_the_normal_rate_only():
    n = np.array([0.0, 0.0, 1.0])
    ref = AdmittanceReference(n, 0.094, 10.0, 10.0, 3)
    x = np.array([0.1, -0.6, 0.110])  # 16 mm above: (3.9) asks 20/15 + 4500·0.016/15 m/s
    x_d, xdot_d, R = np.array([0.12, -0.6, 0.094]), np.array([0.01, 0.0, 0.0]), np.eye(3)
    free = ref.compute(x, x_d, xdot_d, R, R, 20.0, 4500.0, 15.0).copy()
    assert free[2] == pytest.approx(-(20.0 + 4500.0 * 0.016) / 15.0)
    lim = ref.compute(x, x_d, xdot_d, R, R, 20.0, 4500.0, 15.0, rate_limit=0.05).copy()
    assert lim[2] == pytest.approx(-0.05) and np.array_equal(lim[:2], free[:2])
    x_in = np.array([0.1, -0.6, 0.080])  # 14 mm inside: pulled out at most as fast
    assert ref.compute(x_in, x_d, xdot_d, R, R, 20.0, 4500.0, 15.0, rate_limit=0.05)[2] == pytest.approx(0.05)
