"""Adaptation laws (3.11c, 3.11d): Lyapunov decrease, convergence under excitation,
stability at large Γ·|η|²·dt, projection onto the positive ranges."""

import numpy as np

from forceqp.adaptation import ForceAdaptation, LengthAdaptation

W_TRUE = np.array([5000.0, 20.0])
GAMMA_W = np.array([5000.0, 3000.0])


def v1(W):
    e = W - W_TRUE
    return 0.5 * float(e @ (e / GAMMA_W))


def test_force_law_decreases_v1_and_converges_when_exciting():
    fa = ForceAdaptation(4500.0, 15.0, GAMMA_W, [100, 1e6], [0.5, 1e4])
    v_prev = v1(fa.W)
    for k in range(40000):
        # exciting signals: penetration and rate vary independently
        eta = np.array([0.01 + 0.008 * np.sin(0.01 * k), 0.2 * np.cos(0.037 * k)])
        F = float(W_TRUE @ eta)
        fa.update(eta[0], eta[1], F, 1e-3)
        v = v1(fa.W)
        assert v <= v_prev + 1e-12
        v_prev = v
    np.testing.assert_allclose(fa.W, W_TRUE, rtol=1e-3)


def test_force_law_with_printed_eta_is_the_printed_formula():
    """With η = [s, ṡ_r] and Ŵᵀη = F_d, dŴ/dt = −Γ₁η(F_d − F): the update is the same law."""
    fa = ForceAdaptation(4500.0, 15.0, GAMMA_W, [100, 1e6], [0.5, 1e4])
    s, Fd, F = 0.003, 20.0, 14.0
    sdot_r = (Fd - fa.kp * s) / fa.kd
    W0 = fa.W.copy()
    dt = 1e-7  # small step: the exact flow equals the Euler step to first order
    fa.update(s, sdot_r, F, dt)
    euler = W0 - dt * GAMMA_W * np.array([s, sdot_r]) * (Fd - F)
    np.testing.assert_allclose(fa.W, euler, rtol=1e-6)


def test_force_law_stable_when_gain_times_dt_is_huge():
    fa = ForceAdaptation(4500.0, 15.0, np.array([1e9, 1e9]), [100, 1e6], [0.5, 1e4])
    eta = np.array([0.01, 0.5])
    F = float(W_TRUE @ eta)
    for _ in range(100):
        fa.update(eta[0], eta[1], F, 1e-3)
        # the prediction error never changes sign (no overshoot) and ends at ~0
        assert float(fa.W @ eta) <= F + 1e-9
    assert abs(float(fa.W @ eta) - F) < 1e-6
    assert np.all(np.isfinite(fa.W))


def test_projection_keeps_estimates_positive():
    fa = ForceAdaptation(4500.0, 15.0, GAMMA_W, [100, 1e6], [0.5, 1e4])
    for _ in range(1000):
        fa.update(0.0, 1.0, -1e6, 1e-3)  # drives K̂d towards −∞
    assert fa.kd == 0.5 and fa.kp > 0


def test_length_law_decreases_v2_and_converges_when_exciting():
    from forceqp.robots import IiwaKinematics

    kin = IiwaKinematics()
    rng = np.random.default_rng(1)
    a_true = np.array([0.36, 0.42, 0.40, 0.26])
    gamma = np.full(4, 100.0)
    la = LengthAdaptation([0.36, 0.40, 0.42, 0.25], gamma, [0.05, 1.0])
    v_prev = 0.5 * float((la.a - a_true) @ ((la.a - a_true) / gamma))
    for _ in range(3000):
        th = rng.uniform(-2, 2, 7)
        w = rng.normal(size=7)
        Y = kin.regressor_at(th, w)
        la.update(Y, Y @ a_true, 1e-2)
        e = la.a - a_true
        v = 0.5 * float(e @ (e / gamma))
        assert v <= v_prev + 1e-15
        v_prev = v
    # D1 is unobservable (J does not depend on it): it keeps its initial value
    assert la.a[0] == 0.36
    np.testing.assert_allclose(la.a[1:], a_true[1:], atol=1e-6)


def test_length_law_stable_with_huge_gain():
    from forceqp.robots import IiwaKinematics

    kin = IiwaKinematics()
    a_true = np.array([0.36, 0.42, 0.40, 0.26])
    la = LengthAdaptation([0.36, 0.40, 0.42, 0.25], np.full(4, 1e12), [0.05, 1.0])
    th, w = np.full(7, 0.3), np.ones(7)
    Y = kin.regressor_at(th, w)
    for _ in range(10):
        la.update(Y, Y @ a_true, 1e-3)
    assert np.all(np.isfinite(la.a))
    assert np.max(np.abs(Y @ la.a - Y @ a_true)) < 1e-9
