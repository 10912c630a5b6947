"""The robots shipped with forceqp: name → URDF file, default end-effector frame, DOF, source.

Each is a compact URDF in ``forceqp/robots/data/`` written from the manufacturer's published
kinematics and joint limits (the file's header comment cites the documents). ``iiwa-dh`` is the
chapter's arm (NOTES.md), built by D-H without a file.

Joint acceleration limits ā (rad/s², the scenario key ``[robot] acceleration_limits`` defaults
to them) are carried where the maker publishes them, with the source in
``acceleration_source``:

- Franka Emika Panda: the FCI documentation, "Robot and interface specifications", joint-space
  limits table: ddq_max = [15, 7.5, 10, 12.5, 15, 20, 20] rad/s² (A1..A7);
- KUKA LBR iiwa 14 R820: KUKA's specification and brochure give position, velocity and torque
  limits but no joint acceleration limits: none;
- Universal Robots UR5e: the technical specifications give position and speed limits only (the
  controller's acceleration settings are program defaults, not joint limits): none;
- the chapter's D-H iiwa: none (the chapter gives angle and velocity limits only).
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
    #: the maker's published joint acceleration limits ā (rad/s²), None where there are none
    acceleration_limits: tuple[float, ...] | None = None
    acceleration_source: str = "not published by the maker"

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
                     "Franka Emika Panda arm with hand TCP (Franka FCI specifications)",
                     acceleration_limits=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
                     acceleration_source="Franka FCI documentation, 'Robot and interface "
                                         "specifications', ddq_max"),
        ShippedRobot("ur5e", "ur5e.urdf", "tool0", 6,
                     "Universal Robots UR5e (UR D-H parameters and technical specifications)"),
    )
}


def shipped() -> list[ShippedRobot]:
    """The shipped robots in a fixed order (the chapter's arm first)."""
    return list(ROBOTS.values())
