"""The surface seam (issue 21): penetration, normal and closest point of a plane, a sphere and a
cylinder against independent oracles (finite differences of the distance, numpy geometry), the
curved spring-damper law, and the kinematic plant's force vector along the true normal."""

from __future__ import annotations

import numpy as np
import pytest

from forceqp.plants.contact import Surface, SurfaceGeometry
from forceqp.scenario import load_scenario
from forceqp.scenario.build import make_plant

RNG = np.random.default_rng(7)
SHAPES = {
    "plane": SurfaceGeometry("plane", point=[0.1, -0.2, 0.3],
                             normal=np.array([0.0, np.sin(0.4), np.cos(0.4)])),
    "sphere": SurfaceGeometry("sphere", center=[0.5, -0.1, 0.0], radius=0.25),
    "cylinder": SurfaceGeometry("cylinder", center=[0.4, 0.0, 0.3], radius=0.2,
                                axis=np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)),
}


def distance_oracle(shape: str, g: SurfaceGeometry, x: np.ndarray) -> float:
    """The signed distance (> 0 outside) written from the shapes' definitions."""
    if shape == "plane":
        return float(np.dot(x - g.point, g.normal))
    r = x - g.center
    if shape == "cylinder":
        r = r - np.dot(r, g.axis) * g.axis
    return float(np.linalg.norm(r) - g.radius)


@pytest.mark.parametrize("shape", list(SHAPES))
def test_frame_matches_the_distance_and_its_gradient(shape):
    g = SHAPES[shape]
    h = 1e-6
    for _ in range(20):
        x = g.center + RNG.normal(scale=0.3, size=3) if shape != "plane" else RNG.normal(size=3)
        s = g.penetration(x)
        assert s == pytest.approx(-distance_oracle(shape, g, x), abs=1e-15)
        assert g.signed_distance(x) == pytest.approx(distance_oracle(shape, g, x), abs=1e-15)
        n = g.normal_at(x)
        grad = np.array([(distance_oracle(shape, g, x + h * e) - distance_oracle(shape, g, x - h * e))
                         / (2 * h) for e in np.eye(3)])
        assert np.allclose(n, grad, atol=1e-8)
        p = g.closest_point(x)
        assert abs(distance_oracle(shape, g, p)) < 1e-12  # on the surface
        assert np.allclose(x - p, -s * n, atol=1e-14)  # along the normal


def test_shift_moves_the_surface_towards_the_tool():
    n, p = np.zeros(3), np.zeros(3)
    x = np.array([0.5, -0.1, 0.3])
    for g in SHAPES.values():
        assert g.frame(x, n, p, 0.003) == pytest.approx(g.frame(x, n, p) + 0.003, abs=1e-15)


def test_on_the_axis_the_normal_is_the_fallback():
    g = SurfaceGeometry("cylinder", center=[0, 0, 0], radius=0.1, axis=[1.0, 0, 0], normal=[0, 0, 1.0])
    assert np.array_equal(g.normal_at(np.array([0.3, 0.0, 0.0])), [0, 0, 1.0])
    with pytest.raises(ValueError, match="unknown surface shape"):
        SurfaceGeometry("cone")


@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
def test_curved_spring_damper_along_the_true_normal(shape):
    g = SHAPES[shape]
    surf = Surface(g.point, g.normal, 5000.0, 20.0, geometry=g, contact_loss_time=1.0,
                   contact_loss_distance=0.01)
    n0 = g.normal_at(g.center + np.array([0.05, 0.1, 0.3]))
    x = g.closest_point(g.center + 0.3 * n0) - 0.003 * n0  # 3 mm inside
    xdot = np.array([0.01, -0.02, 0.005])
    F, s, sdot = surf.force(x, xdot, 0.0)
    h = 1e-7
    sdot_fd = (-distance_oracle(shape, g, x + h * xdot) + distance_oracle(shape, g, x - h * xdot)) / (2 * h)
    assert s == pytest.approx(0.003, abs=1e-12) and sdot == pytest.approx(sdot_fd, abs=1e-8)
    assert F == pytest.approx(5000.0 * s + 20.0 * sdot, rel=1e-14)
    assert np.allclose(surf.normal_now, n0, atol=1e-12)
    # contact loss: the surface shrinks away by 1 cm, the tool is 7 mm outside
    F, s, _ = surf.force(x, xdot, 1.5)
    assert F == 0.0 and s == pytest.approx(-0.007, abs=1e-12)


def test_kinematic_plant_force_vector_is_the_reading_along_the_true_normal():
    sc = load_scenario("sphere-polish")
    plant = make_plant(sc)
    g = sc.surface.geometry()
    plant.reset(sc.robot.theta0)
    pressed = 0
    for _ in range(600):  # the tool pushed along −n(x) at 5 cm/s, sliding sideways at 2 cm/s
        s = plant.sense()
        n = g.normal_at(s.x)
        J = plant.robot.jacobian(s.theta, plant.params, rows=3)
        omega = np.linalg.pinv(J) @ (-0.05 * n + 0.02 * np.cross(n, [1.0, 0, 0]))
        if s.force > 0:
            pressed += 1
            assert np.allclose(s.force_vec, s.force * n, rtol=1e-14, atol=1e-14)
            assert s.force == pytest.approx(max(0.0, 5000.0 * g.penetration(s.x) - 20.0 * (n @ s.xdot)),
                                            rel=1e-12)
        else:
            assert np.allclose(s.force_vec, 0.0)
        plant.step(omega, 1e-3)
    assert pressed > 20
