"""Shipped URDF robots on the physics plant: the generated Pinocchio model puts the tool where
the robot model does, and panda-circle-mujoco runs."""

import numpy as np
import pinocchio as pin
import pytest

import forceqp
from forceqp.robots.registry import ROBOTS
from forceqp.robots.urdf import TOOL_FRAME, UrdfRobot


@pytest.mark.parametrize("name", ["iiwa14", "panda", "ur5e"])
def test_pinocchio_model_puts_the_tool_where_the_robot_model_does(name):
    info = ROBOTS[name]
    robot = UrdfRobot(info.path, info.end_effector, tool_offset=(0.01, -0.02, 0.03),
                      base_position=(0.1, -0.2, 0.3), base_rpy=(0.1, -0.2, 0.7))
    rng = np.random.default_rng(4)
    for p in (robot.true_params, robot.true_params + rng.uniform(-0.02, 0.02, robot.n_params)):
        model = robot.pinocchio_model(p)
        data = model.createData()
        tool = model.getFrameId(TOOL_FRAME)
        for _ in range(5):
            theta = rng.uniform(-1.5, 1.5, robot.n)
            pin.framesForwardKinematics(model, data, theta)
            pose = robot.pose(theta, p)
            np.testing.assert_allclose(data.oMf[tool].translation, pose.position, atol=1e-12)
            np.testing.assert_allclose(data.oMf[tool].rotation, pose.rotation, atol=1e-12)
    with pytest.raises(ValueError, match="parameters expected"):
        robot.pinocchio_model(np.zeros(robot.n_params + 1))


def test_panda_circle_mujoco_tracks_without_breaking_limits():
    tr = forceqp.simulate("panda-circle-mujoco", solver="reference", duration=2.5)
    assert not tr.attrs["diverged"]
    steady = tr[tr["t"] >= 2.0]
    d = steady[["x", "y"]].to_numpy() - steady[["x_d", "y_d"]].to_numpy()  # plane z = const
    # measured (forceqp run panda-circle-mujoco --solver reference): 0.0067 mm RMSE over [2, 3) s
    assert np.sqrt((d**2).sum(axis=1).mean()) < 5e-5
    assert tr["angle_violation"].max() == 0.0
    assert tr.loc[tr["t"] >= 0.1, "velocity_violation"].max() <= 1e-6
    assert tr["qdot_track_err"].max() > 0.0  # the servo is a real one
    # the tool presses: MuJoCo's contact force near F_d = 20 N over [2, 2.5) s, the sensor's
    # reading the same force (no noise configured)
    f, fd = steady["force_true_n"].to_numpy(), steady["force_d_n"].to_numpy()
    assert np.all(fd == 20.0)
    assert np.abs(f - fd).max() < 2.5  # measured 1.80 N (the chapter's law: K̂p learns slowly)
    assert f.max() - f.min() < 0.3     # measured 0.09 N: a steady press, no chatter
    np.testing.assert_allclose(steady["force_n"].to_numpy(), f, rtol=1e-9)
