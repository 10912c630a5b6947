"""A test-side ``panda-circle-mujoco``: the chapter's circle with 20 N on example-robot-data's
Panda (fingers locked) on the physics plant, with the chapter's controller.

The shipped Panda and its robot model come from the robots issue; here the controller's robot
model is a test-side :class:`SegmentKinematics` on the same Pinocchio model: the tool position
split into four segments between joint origins, x(θ, p) = Σ_k p_k u_k(θ) with u_k = segment_k/ℓ_k
(ℓ_k the segment's length at θ0), so p = ℓ is the true arm and x is linear in p (eq. 3.3).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from forceqp.loop import Controller
from forceqp.scenario.build import mujoco_plant as mujoco_plant_from_scenario
from forceqp.loop.simulator import run_steps
from forceqp.robots.base import JointLimits, RobotModel
from forceqp.scenario import scenario_from_dict
from forceqp.loop.recorder import Recorder as TraceBuffer
from support import panda_arm

READY = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])
#: Segment ends: the origins of joints 2, 4, 6 and the TCP (joint ids of the reduced model).
SPLIT = (2, 4, 6)


class SegmentKinematics(RobotModel):
    """Tool position as four scaled segments of a Pinocchio chain (module docstring)."""

    n_params = 4
    param_names = ("L1", "L2", "L3", "L4")

    def __init__(self, model: pin.Model, tool: int, limits: JointLimits, theta0: np.ndarray):
        self.model, self.data, self.tool, self.limits = model, model.createData(), tool, limits
        self.name, self.n = "panda-segments", model.nv
        self._U = np.zeros((3, 4))
        self._JK = np.zeros((4, 3, model.nv))
        self._Jang = np.zeros((3, model.nv))
        self._R = np.eye(3)
        self.lengths = np.ones(4)
        self.update(theta0, scale=False)
        self.lengths = np.linalg.norm(self._U, axis=0)

    def update(self, theta: np.ndarray, scale: bool = True) -> None:
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, theta)
        pin.updateFramePlacements(m, d)
        pts = [d.oMi[j].translation for j in SPLIT] + [d.oMf[self.tool].translation]
        jacs = [pin.getJointJacobian(m, d, j, pin.LOCAL_WORLD_ALIGNED)[:3] for j in SPLIT]
        Jt = pin.getFrameJacobian(m, d, self.tool, pin.LOCAL_WORLD_ALIGNED)
        jacs.append(Jt[:3])
        prev_p, prev_J = np.zeros(3), np.zeros((3, m.nv))
        L = self.lengths if scale else np.ones(4)
        for k in range(4):
            self._U[:, k] = (pts[k] - prev_p) / L[k]
            self._JK[k] = (jacs[k] - prev_J) / L[k]
            prev_p, prev_J = pts[k], jacs[k]
        self._Jang[:] = Jt[3:]
        self._R[:] = d.oMf[self.tool].rotation

    def position_at(self, params, out=None):
        out = np.empty(3) if out is None else out
        out[:] = self._U @ params
        return out

    def rotation(self):
        return self._R

    def jacobian_at(self, params, rows=6, out=None):
        out = np.empty((rows, self.n)) if out is None else out
        out[:3] = np.tensordot(params, self._JK, axes=1)
        if rows == 6:
            out[3:] = self._Jang
        return out

    def regressor(self, omega, out=None):
        out = np.empty((3, 4)) if out is None else out
        out[:] = (self._JK @ omega).T
        return out


def panda_scenario(model, tool, duration=3.0):
    robot = SegmentKinematics(model, tool, JointLimits(model.lowerPositionLimit,
                                                       model.upperPositionLimit,
                                                       -model.velocityLimit, model.velocityLimit),
                              READY)
    x0 = robot.pose(READY, robot.lengths).position
    plane_z = float(x0[2] - 0.016)  # the chapter's 16 mm approach
    center = [float(x0[0] - 0.1), float(x0[1]), plane_z]
    data = {
        "name": "panda-circle-mujoco", "duration": duration, "dt": 0.001, "task": "pose",
        "robot": {"theta0": READY.tolist(), "theta_min": model.lowerPositionLimit.tolist(),
                  "theta_max": model.upperPositionLimit.tolist(),
                  "dtheta_min": (-model.velocityLimit).tolist(),
                  "dtheta_max": model.velocityLimit.tolist(),
                  "lengths": robot.lengths.tolist(),
                  "lengths_estimate": (robot.lengths * np.array([1.0, 0.95, 1.05, 0.96])).tolist()},
        "surface": {"point": [float(x0[0]), float(x0[1]), plane_z], "normal": [0.0, 0.0, 1.0],
                    "stiffness": 5000.0, "damping": 20.0, "stiffness_estimate": 4500.0,
                    "damping_estimate": 15.0},
        "path": {"type": "circle", "center": center, "radius": 0.1, "omega": 0.5,
                 "u": [1.0, 0.0, 0.0], "v": [0.0, -1.0, 0.0]},
        "force": {"type": "constant", "value": 20.0},
        "plant": {"type": "mujoco"},
    }
    return scenario_from_dict(data), robot


def run_panda(solver="reference", duration=3.0):
    model, tool = panda_arm()
    sc, robot = panda_scenario(model, tool, duration)
    ctl = Controller.from_scenario(sc, solver, robot=robot)
    plant = mujoco_plant_from_scenario(sc, model=model, tool_frame=tool)
    trace = TraceBuffer(sc.steps, 7, 4)
    dq = np.zeros((sc.steps, 7))

    def observer(k, problem, solution, omega, fallback):
        dq[k] = plant._sensed.dtheta

    ran, diverged, _ = run_steps(ctl, plant, sc.robot.theta0, sc.dt, sc.steps, trace, observer)
    return sc, ctl, trace.to_frame(), dq[:ran], diverged


def test_segment_kinematics_is_exact_at_the_true_lengths():
    model, tool = panda_arm()
    sc, robot = panda_scenario(model, tool)
    data = model.createData()
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = READY + rng.uniform(-0.3, 0.3, 7)
        pin.framesForwardKinematics(model, data, q)
        robot.update(q)
        np.testing.assert_allclose(robot.position_at(robot.lengths), data.oMf[tool].translation,
                                   atol=1e-12)
        J = pin.computeFrameJacobian(model, data, q, tool, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(robot.jacobian_at(robot.lengths), J, atol=1e-12)
        w = rng.standard_normal(7)
        np.testing.assert_allclose(robot.regressor(w) @ robot.lengths, J[:3] @ w, atol=1e-12)


def test_panda_circle_on_the_physics_plant():
    sc, ctl, df, dq, diverged = run_panda()
    assert not diverged
    t = df["t"].to_numpy()
    late = t >= 2.0
    e = df[["x", "y"]].to_numpy() - df[["x_d", "y_d"]].to_numpy()
    assert np.sqrt(np.mean(np.sum(e[late] ** 2, axis=1))) <= 0.02e-3
    assert df["angle_violation"].max() == 0.0
    assert df["force_true_n"].to_numpy()[late].min() > 15.0
    lim = ctl.robot.limits
    excess = np.maximum(0.0, np.maximum(dq - lim.dtheta_max, lim.dtheta_min - dq)).max(axis=1)
    assert excess[t >= 0.3].max() == 0.0
