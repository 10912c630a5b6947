"""Property tests (Hypothesis, derandomized, bounded example counts, shrinking) of the robot
models' compiled kinematics over generated θ, ω, p: the regressor identity
J_pos(θ, p) ω = Y(θ, ω) p (what the kinematic adaptation laws fit), Y linear in ω, and J_pos
against central finite differences of x(θ, p) (an oracle independent of both kernels), for the
chapter's D-H iiwa and a shipped URDF (the UR5e, with a moved and turned base)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from forceqp.robots import ROBOTS, IiwaKinematics, UrdfRobot

SETTINGS = settings(derandomize=True, deadline=None, database=None, max_examples=60,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

DH_LENGTHS = np.array([0.36, 0.42, 0.40, 0.26])


def _robots():
    ur5e = ROBOTS["ur5e"]
    urdf = UrdfRobot(ur5e.path, ur5e.end_effector, (0.0, 0.0, 0.05), (0.3, -0.2, 0.1), (0.2, -0.1, 0.7))
    return {"iiwa-dh": (IiwaKinematics(), DH_LENGTHS), "ur5e": (urdf, urdf.true_params)}


ROBOT_MODELS = _robots()


def _case(name):
    rob, p_true = ROBOT_MODELS[name]
    angle = st.floats(-np.pi, np.pi, allow_nan=False)
    rate = st.floats(-3.0, 3.0, allow_nan=False)
    rel = st.floats(-0.2, 0.2, allow_nan=False)
    return st.tuples(hnp.arrays(float, rob.n, elements=angle), hnp.arrays(float, rob.n, elements=rate),
                     hnp.arrays(float, rob.n, elements=rate),
                     hnp.arrays(float, p_true.size, elements=rel).map(lambda r: p_true * (1.0 + r)))


@pytest.mark.parametrize("name", list(ROBOT_MODELS))
def test_regressor_identity_and_jacobian(name):
    rob, _ = ROBOT_MODELS[name]

    @SETTINGS
    @given(_case(name))
    def check(case):
        theta, w, w2, p = case
        J = rob.jacobian(theta, p, rows=3)
        Y = rob.regressor_at(theta, w)
        assert Y.shape == (3, rob.n_params)
        scale = 1.0 + np.abs(J).sum(axis=1).max() * np.abs(w).max()
        np.testing.assert_allclose(Y @ p, J @ w, rtol=0, atol=1e-13 * scale)
        # Y(θ, ω) is linear in ω
        Y2, Ys = rob.regressor_at(theta, w2), rob.regressor_at(theta, w + 2.0 * w2)
        np.testing.assert_allclose(Ys, Y + 2.0 * Y2, rtol=0, atol=1e-12 * (1.0 + np.abs(Ys).max()))
        # J_pos(θ, p) against central differences of x(θ, p)
        h = 1e-6
        fd = np.empty_like(J)
        for j in range(rob.n):
            e = np.zeros(rob.n)
            e[j] = h
            fd[:, j] = (rob.pose(theta + e, p).position - rob.pose(theta - e, p).position) / (2 * h)
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7)

    check()
