"""The closed loop as a composition: plant.sense → controller.step → record → plant.step.

- :mod:`.simulator` — :func:`run_steps`, :class:`Simulation`, :func:`simulate`;
- :mod:`.warmup` — load the compiled code paths before a timed run;
- :mod:`.recorder` — the one trace contract (columns and the row writer);
- :mod:`.controller` — the public :class:`Controller` (the core's, with ``from_scenario``).
"""

from __future__ import annotations

from ..plants.base import Plant, Sensed
from ..plants.kinematic import KinematicPlant
from .controller import Controller
from .recorder import Recorder, columns
from .simulator import Simulation, run_steps, simulate

__all__ = ["Controller", "KinematicPlant", "Plant", "Sensed", "Simulation", "Recorder", "columns",
           "run_steps", "simulate"]
