"""Kinematics of the iiwa: pose against an independent D-H product, Jacobian against finite
differences, and the regressor identity of eq. (3.3)."""

import numpy as np
import pinocchio as pin
import pytest

from forceqp.robots.iiwa_dh import IiwaKinematics, build_model

TRUE = np.array([0.36, 0.42, 0.40, 0.26])
ALPHA = [-np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, 0.0]


def dh_product(theta, a):
    """world_T_tool = Rz(-pi/2) * prod Rz(theta_i) Tz(d_i) Rx(alpha_i), written out here."""
    d = [a[0], 0.0, a[1], 0.0, a[2], 0.0, a[3]]

    def rz(q):
        c, s = np.cos(q), np.sin(q)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def rx(q):
        c, s = np.cos(q), np.sin(q)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def tz(z):
        T = np.eye(4)
        T[2, 3] = z
        return T

    T = rz(-np.pi / 2)
    for i in range(7):
        T = T @ rz(theta[i]) @ tz(d[i]) @ rx(ALPHA[i])
    return T


@pytest.fixture(scope="module")
def kin():
    return IiwaKinematics()


def test_initial_pose_matches_notes(kin):
    th0 = np.array([0, np.pi / 3, 0, np.pi / 3, 0, np.pi / 3, 0])
    pose = kin.pose(th0, TRUE)
    np.testing.assert_allclose(pose.position, [0.0, -0.71014083, 0.11], atol=1e-8)
    np.testing.assert_allclose(pose.rotation[:, 2], [0, 0, -1], atol=1e-12)  # tool points down


def test_pose_against_independent_dh_product(kin):
    rng = np.random.default_rng(1)
    for _ in range(200):
        th = rng.uniform(-np.pi, np.pi, 7)
        a = rng.uniform(0.1, 0.6, 4)
        T = dh_product(th, a)
        pose = kin.pose(th, a)
        np.testing.assert_allclose(pose.position, T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(pose.rotation, T[:3, :3], atol=1e-12)


def test_plain_pinocchio_model_agrees(kin):
    rng = np.random.default_rng(2)
    a = rng.uniform(0.1, 0.6, 4)
    model = build_model(a)
    data = model.createData()
    fid = model.getFrameId("tool")
    for _ in range(20):
        th = rng.uniform(-2, 2, 7)
        pin.framesForwardKinematics(model, data, th)
        np.testing.assert_allclose(data.oMf[fid].translation, kin.pose(th, a).position, atol=1e-12)
        pin.computeJointJacobians(model, data, th)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J, kin.jacobian(th, a), atol=1e-12)


def test_jacobian_against_finite_differences(kin):
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(50):
        th = rng.uniform(-2, 2, 7)
        a = TRUE + rng.uniform(-0.05, 0.05, 4)
        J = kin.jacobian(th, a)
        p0, R0 = kin.pose(th, a).position, kin.pose(th, a).rotation
        for j in range(7):
            tp, tm = th.copy(), th.copy()
            tp[j] += h
            tm[j] -= h
            Pp, Pm = kin.pose(tp, a), kin.pose(tm, a)
            dp = (Pp.position - Pm.position) / (2 * h)
            # angular velocity in the world frame: log(R(θ+h) R(θ−h)ᵀ)/(2h)
            dw = pin.log3(Pp.rotation @ Pm.rotation.T) / (2 * h)
            assert np.max(np.abs(dp - J[:3, j])) <= 1e-6
            assert np.max(np.abs(dw - J[3:, j])) <= 1e-6
        assert p0 is not None and R0 is not None


def test_regressor_identity(kin):
    rng = np.random.default_rng(4)
    for _ in range(500):
        th = rng.uniform(-2, 2, 7)
        w = rng.normal(size=7)
        a = rng.uniform(0.05, 1.0, 4)
        Y = kin.regressor_at(th, w)
        assert Y.shape == (3, 4)
        Jw = kin.jacobian(th, a, rows=3) @ w
        assert np.max(np.abs(Jw - Y @ a)) <= 1e-12


def test_jacobian_is_linear_in_lengths(kin):
    rng = np.random.default_rng(5)
    th = rng.uniform(-2, 2, 7)
    a, b = rng.uniform(0.1, 0.5, 4), rng.uniform(0.1, 0.5, 4)
    Ja, Jb, Jab = kin.jacobian(th, a), kin.jacobian(th, b), kin.jacobian(th, a + b)
    np.testing.assert_allclose(Jab[:3], Ja[:3] + Jb[:3], atol=1e-14)
    np.testing.assert_allclose(Jab[3:], Ja[3:], atol=1e-14)  # orientation rows do not depend on a
    # d1 does not enter the Jacobian (NOTES.md: D̂1 never moves)
    e1 = np.array([1.0, 0, 0, 0])
    assert np.max(np.abs(kin.jacobian(th, e1, rows=3))) < 1e-14
