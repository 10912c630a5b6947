"""The robots shipped with forceqp: name → URDF file, default end-effector frame, DOF, source.

Each is a compact URDF in ``forceqp/robots/data/`` written from the manufacturer's published
kinematics and joint limits (the file's header comment cites the documents). ``iiwa-dh`` is the
chapter's arm (NOTES.md), built by D-H without a file.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass
from importlib import resources


@dataclass(frozen=True)
class ShippedRobot:
    """One shipped robot: ``file`` inside ``forceqp/robots/data``, default ``end_effector``."""

    name: str
    file: str | None
    end_effector: str | None
    dof: int
    source: str

    @property
    def path(self) -> pathlib.Path | None:
        """Absolute path of the URDF (None for the D-H arm)."""
        if self.file is None:
            return None
        return pathlib.Path(str(resources.files("forceqp.robots").joinpath("data", self.file)))


ROBOTS: dict[str, ShippedRobot] = {
    r.name: r
    for r in (
        ShippedRobot("iiwa-dh", None, "tool", 7,
                     "the chapter's KUKA LBR iiwa by D-H, learnable D1, D3, D5, D7 (NOTES.md)"),
        ShippedRobot("iiwa14", "iiwa14.urdf", "iiwa_link_ee", 7,
                     "KUKA LBR iiwa 14 R820 (KUKA specification and brochure)"),
        ShippedRobot("panda", "panda.urdf", "panda_hand_tcp", 7,
                     "Franka Emika Panda arm with hand TCP (Franka FCI specifications)"),
        ShippedRobot("ur5e", "ur5e.urdf", "tool0", 6,
                     "Universal Robots UR5e (UR D-H parameters and technical specifications)"),
    )
}


def shipped() -> list[ShippedRobot]:
    """The shipped robots in a fixed order (the chapter's arm first)."""
    return list(ROBOTS.values())
