"""Helpers shared by several test modules (no test module imports another; fixtures are in
conftest.py): the example-robot-data arms, a user's UR5 scenario document, and a physics plant
of the chapter's iiwa with the motions that press and slide its tool."""

from __future__ import annotations

import os
import pathlib
from importlib import metadata

import numpy as np
import pinocchio as pin

from forceqp.plants import mujoco_model as mm
from forceqp.plants.contact import ForceSensor
from forceqp.plants.mujoco import MujocoPlant
from forceqp.robots.inertia import iiwa_dh_dynamic_model

#: The chapter's lengths and a start pose of the iiwa (the tool pointing down).
LENGTHS = np.array([0.36, 0.42, 0.40, 0.26])
THETA0 = np.array([0.0, np.pi / 3, 0.0, np.pi / 3, 0.0, np.pi / 3, 0.0])

# -- example-robot-data's arms, a user's UR5 scenario --------------------------------------

def panda_urdf() -> str:
    """example-robot-data's Panda URDF (installed with the cmeel example-robot-data package)."""
    base = os.path.dirname(pin.__file__)
    while base != os.path.dirname(base) and not os.path.isdir(os.path.join(base, "share")):
        base = os.path.dirname(base)
    path = os.path.join(base, "share", "example-robot-data", "robots", "panda_description", "urdf",
                        "panda.urdf")
    assert os.path.isfile(path), f"example-robot-data's panda.urdf not found at {path}"
    return path


def panda_arm() -> tuple[pin.Model, int]:
    """The Panda arm: fingers locked (merged into the hand by buildReducedModel), tool = TCP."""
    full = pin.buildModelFromUrdf(panda_urdf())
    locked = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    arm = pin.buildReducedModel(full, locked, pin.neutral(full))
    return arm, arm.getFrameId("panda_hand_tcp")


def continuous_ur5e_urdf(directory) -> tuple[str, str]:
    """The shipped UR5e with every joint made continuous (a URDF like UR's older ones, or
    Kinova's), written into ``directory``; returns (path, end-effector frame)."""

    from forceqp.robots.registry import ROBOTS as SHIPPED_ROBOTS

    info = SHIPPED_ROBOTS["ur5e"]
    path = pathlib.Path(directory) / "ur5e_continuous.urdf"
    path.write_text(pathlib.Path(info.path).read_text().replace('type="revolute"', 'type="continuous"'))
    return str(path), info.end_effector


ERD = metadata.distribution("example-robot-data").locate_file(
    "cmeel.prefix/share/example-robot-data/robots")


ERD_UR5 = str(ERD / "ur_description/urdf/ur5_robot.urdf")


ERD_PANDA = str(ERD / "panda_description/urdf/panda.urdf")


UR5_THETA0 = [0.0, -1.9, 1.9, -1.5707963267948966, -1.5707963267948966, 0.0]


def scenario_doc(robot: str) -> str:
    """A user's scenario around a [robot] table; the plane and circle sit at the UR5's start."""
    return f"""
name = "user"
duration = 13.0
dt = 0.001
task = "pose"
[robot]
{robot}
[surface]
point = [0.3495019340830111, 0.10915, 0.39303653726715116]
normal = [0.0, 0.0, 1.0]
stiffness = 5000.0
damping = 20.0
[path]
type = "circle"
center = [0.2495019340830111, 0.10915, 0.39303653726715116]
radius = 0.1
omega = 0.5
u = [1.0, 0.0, 0.0]
v = [0.0, 1.0, 0.0]
[force]
type = "constant"
value = 20.0
"""


def ur5_doc(extra: str = "", urdf: str = ERD_UR5, theta0=UR5_THETA0) -> str:
    return scenario_doc(f'model = "urdf"\nurdf = "{urdf}"\nend_effector = "tool0"\n'
                f"theta0 = {list(theta0)!r}\n{extra}")


# -- a physics plant of the chapter's iiwa ----------------------------------------------

PLANE_Z = 0.094


DT = 0.001
K, D = 5000.0, 20.0


def make_plant(friction=0.3, plane_z=PLANE_Z, sensor=None, gravity=True, timestep=0.0005,
               **faults) -> MujocoPlant:
    model = iiwa_dh_dynamic_model(LENGTHS)
    kp, kv = mm.critically_damped_gains(model, THETA0, 400.0)
    geo = mm.PlantGeometry(model.getFrameId("tool"), np.array([0.0, 0.0, plane_z]),
                           np.array([0.0, 0.0, 1.0]), K, D, friction, 0.005, 0.05, timestep, gravity,
                           THETA0, kp, kv)
    return MujocoPlant(model, geo, sensor or ForceSensor(), **faults)


class Hold:
    """Resolved-rate motion on the true model (independent of the plant's own readings of ẋ):
    ω = J⁺ [g (x_t − x); g log(R0 Rᵀ)] towards a moving target x_t(t), orientation held."""

    def __init__(self, gain=30.0):
        self.model = iiwa_dh_dynamic_model(LENGTHS)
        self.data = self.model.createData()
        self.tool = self.model.getFrameId("tool")
        self.gain = gain
        pin.framesForwardKinematics(self.model, self.data, THETA0)
        self.R0 = self.data.oMf[self.tool].rotation.copy()

    def omega(self, theta, target, velocity=np.zeros(3)):
        pin.framesForwardKinematics(self.model, self.data, theta)
        M = self.data.oMf[self.tool]
        J = pin.computeFrameJacobian(self.model, self.data, theta, self.tool,
                                     pin.LOCAL_WORLD_ALIGNED)
        err = np.r_[velocity + self.gain * (target - M.translation),
                    self.gain * pin.log3(self.R0 @ M.rotation.T)]
        return np.linalg.lstsq(J, err, rcond=None)[0]


def press(plant, depth, seconds=1.0, hold=None, x0=None):
    """Press the tool ``depth`` below the undeformed plane and hold it; return the last reading."""
    hold = hold or Hold()
    plant.reset(THETA0)
    s = plant.sense()
    target = (s.x if x0 is None else x0).copy()
    target[2] = PLANE_Z - depth
    for _ in range(int(round(seconds / DT))):
        s = plant.sense()
        assert plant.step(hold.omega(s.theta, target), DT)
    return plant.sense()


def slide(plant, speed, steps=300, skip=100, depth=0.004):
    """Press ``depth`` and slide along x at ``speed``; yield (reading, plant) after ``skip``."""
    hold = Hold()
    s = press(plant, depth, seconds=0.5, hold=hold)
    target = s.x.copy()
    target[2] = PLANE_Z - depth
    v = np.array([speed, 0.0, 0.0])
    for k in range(steps):
        s = plant.sense()
        if k >= skip:
            yield s
        assert plant.step(hold.omega(s.theta, target + v * (k * DT), v), DT)
