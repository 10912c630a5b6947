"""Contact: spring-damper along the normal, never pulling, zero out of contact; any plane."""

import numpy as np

from forceqp.plants.contact import ForceSensor, Surface, contact_force


def surface(point=(0, 0, 0.094), normal=(0, 0, 1.0), kp=5000.0, kd=20.0, **events):
    return Surface(np.array(point, float), np.array(normal, float), kp, kd, **events)


def test_spring_damper_and_no_pull():
    s = surface()
    F, pen, rate = s.force(np.array([0, 0, 0.090]), np.array([0, 0, -0.01]))
    assert np.isclose(pen, 0.004) and np.isclose(rate, 0.01)
    assert np.isclose(F, 5000 * 0.004 + 20 * 0.01)
    # pulling out fast: the spring-damper would be negative, the contact force is 0
    F, _, _ = s.force(np.array([0, 0, 0.0939]), np.array([0, 0, 1.0]))
    assert F == 0.0
    # out of contact
    F, pen, _ = s.force(np.array([0, 0, 0.2]), np.array([0, 0, -1.0]))
    assert F == 0.0 and pen < 0
    assert contact_force(-1e-3, 5.0, 5000, 20) == 0.0


def test_tilted_plane():
    n = np.array([0.0, np.sin(0.3), np.cos(0.3)])
    p0 = np.array([0.1, -0.5, 0.1])
    s = surface(point=p0, normal=n)
    x = p0 - 0.002 * n + 0.05 * np.array([1.0, 0, 0])  # 2 mm inside, moved along the plane
    F, pen, _ = s.force(x, np.zeros(3))
    assert np.isclose(pen, 0.002) and np.isclose(F, 10.0)


def test_fault_events_and_sensor():
    s = surface(contact_loss_time=1.0, contact_loss_distance=0.05, stiffness_jump_time=2.0,
                stiffness_jump_factor=4.0)
    x = np.array([0, 0, 0.090])
    assert s.force(x, np.zeros(3), 0.9)[0] > 0
    assert s.force(x, np.zeros(3), 1.1)[0] == 0.0  # surface moved away
    assert np.isclose(s.stiffness_at(2.5), 20000.0)
    sensor = ForceSensor(dropout_start=0.5, dropout_duration=0.1, bias=1.5)
    assert np.isnan(sensor.measure(10.0, 0.55))
    assert sensor.measure(10.0, 0.7) == 11.5
