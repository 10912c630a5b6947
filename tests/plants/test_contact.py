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


def test_boundaries_of_the_contact_and_the_events():
    """s = 0 is not a contact (even moving in); events act from their time on, inclusive, a
    time of 0 included and −1 never; the dropout window is [start, start + duration)."""
    assert contact_force(0.0, 1.0, 5000.0, 20.0) == 0.0
    assert contact_force(1e-3, 0.0, 5000.0, 20.0) == 5.0
    s = surface(contact_loss_time=1.0, contact_loss_distance=0.05, stiffness_jump_time=2.0,
                stiffness_jump_factor=3.0)
    assert s.offset_at(1.0 - 1e-9) == 0.094 and s.offset_at(1.0) == 0.094 - 0.05
    assert s.stiffness_at(2.0 - 1e-9) == 5000.0 and s.stiffness_at(2.0) == 15000.0
    assert s.penetration(np.array([0.0, 0.0, 0.09]), 0.5) == 0.094 - 0.09
    assert s.penetration(np.array([0.0, 0.0, 0.09]), 1.5) == (0.094 - 0.05) - 0.09
    at0 = surface(contact_loss_time=0.0, contact_loss_distance=0.01, stiffness_jump_time=0.0)
    assert at0.offset_at(0.0) == 0.094 - 0.01 and at0.stiffness_at(0.0) == 20000.0
    never = surface()
    assert never.offset_at(1e9) == 0.094 and never.stiffness_at(1e9) == 5000.0
    sensor = ForceSensor(dropout_start=0.0, dropout_duration=0.1)
    assert np.isnan(sensor.measure(10.0, 0.0)) and np.isnan(sensor.measure(10.0, 0.1 - 1e-9))
    assert sensor.measure(10.0, 0.1) == 10.0 and ForceSensor().measure(10.0, 0.0) == 10.0


def test_sensor_noise_is_seeded_gaussian_and_reset_restarts_it():
    sensor = ForceSensor(noise_std=0.5, bias=0.25, seed=7)
    first = np.array([sensor.measure(10.0, k * 1e-3) for k in range(4000)])
    twin = 10.25 + 0.5 * np.random.default_rng(7).standard_normal(4000)  # the same draws
    np.testing.assert_allclose(first, twin, rtol=0, atol=1e-12)
    sensor.reset()
    np.testing.assert_array_equal([sensor.measure(10.0, 0.0) for _ in range(4)], first[:4])
    other = ForceSensor(noise_std=0.5, seed=8)
    assert other.measure(10.0, 0.0) != first[0] - 0.25


def test_penetration_and_rate_against_numpy_on_any_plane():
    """(s, ṡ) = (n·p₀ − n·x, −n·ẋ) with every component of n, x, ẋ non-zero."""
    from forceqp.plants.contact import penetration_and_rate

    rng = np.random.default_rng(5)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        x, xdot, offset = rng.normal(size=3), rng.normal(size=3), float(rng.normal())
        s, sdot = penetration_and_rate(offset, n, x, xdot)
        assert abs(s - (offset - n @ x)) <= 1e-14 and abs(sdot + n @ xdot) <= 1e-14


def test_defaults_mean_no_event_and_the_documented_magnitudes():
    """Without event times nothing happens; a loss time alone moves the plane by 5 cm, a jump
    time alone multiplies k_p by 4; t defaults to 0; the sensor's defaults read the true force
    with seed 0's draws when noise is asked for."""
    x = np.array([0.0, 0.0, 0.09])
    s = surface(contact_loss_time=0.5, stiffness_jump_time=0.5)
    assert s.offset_at(0.6) == 0.094 - 0.05 and s.stiffness_at(0.6) == 20000.0
    assert s.penetration(x) == 0.094 - 0.09 and s.force(x, np.zeros(3))[0] == 5000.0 * (0.094 - 0.09)
    assert ForceSensor(dropout_start=-1.0, dropout_duration=2.0).measure(10.0, 0.5) == 10.0
    # a start alone is an empty window; a duration alone is no dropout
    assert ForceSensor(dropout_start=0.5).measure(10.0, 0.7) == 10.0
    assert ForceSensor(dropout_duration=0.5).measure(10.0, 1.2) == 10.0
    noisy = ForceSensor(noise_std=0.5)
    np.testing.assert_allclose([noisy.measure(10.0, 0.0) for _ in range(3)],
                               10.0 + 0.5 * np.random.default_rng(0).standard_normal(3), rtol=0, atol=1e-12)
