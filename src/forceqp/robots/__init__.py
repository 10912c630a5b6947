"""Robot models behind one seam (:class:`~forceqp.robots.base.RobotModel`).

- ``iiwa-dh``: the chapter's 7-DOF KUKA LBR iiwa by D-H (NOTES.md), learnable lengths
  [D1, D3, D5, D7] (:mod:`forceqp.robots.iiwa_dh`).
- any URDF chain (:mod:`forceqp.robots.urdf`), among them the shipped ``iiwa14``, ``panda`` and
  ``ur5e`` (:mod:`forceqp.robots.registry`, :func:`shipped`).
"""

from __future__ import annotations

from .base import JointLimits, Pose, RobotModel
from .iiwa_dh import IiwaKinematics
from .registry import ROBOTS, ShippedRobot, shipped
from .urdf import RobotDescriptionError, UrdfRobot, load_chain

__all__ = ["JointLimits", "Pose", "RobotModel", "IiwaKinematics", "ROBOTS", "ShippedRobot",
           "shipped", "RobotDescriptionError", "UrdfRobot", "load_chain"]
