"""Robot models behind one seam (:class:`~forceqp.robots.base.RobotModel`).

- ``iiwa-dh``: the chapter's 7-DOF KUKA LBR iiwa by D-H (NOTES.md), learnable lengths
  [D1, D3, D5, D7] (:mod:`forceqp.robots.iiwa_dh`).
"""

from __future__ import annotations

from .base import JointLimits, Pose, RobotModel
from .iiwa_dh import IiwaKinematics

__all__ = ["JointLimits", "Pose", "RobotModel", "IiwaKinematics"]
