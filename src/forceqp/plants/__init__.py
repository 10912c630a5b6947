"""Plants: the world the controller acts on, behind one seam (:class:`Plant`: reset, step,
sense → :class:`Sensed`).

- :mod:`.base` — the seam and the reading;
- :mod:`.contact` — the contact surfaces, the penetration along the normal, the force sensor;
- :mod:`.kinematic` — the chapter's kinematic plant (§3.4);
- :mod:`.mujoco_model` — the MuJoCo model generated from a robot's Pinocchio model;
- :mod:`.mujoco` — the physics plant on it.
"""

from __future__ import annotations

from .base import Plant, Sensed
from .kinematic import KinematicPlant

__all__ = ["Plant", "Sensed", "KinematicPlant"]
