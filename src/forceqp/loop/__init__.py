"""The closed loop as a composition: a plant, a controller, and the loop that runs them.

- :mod:`~forceqp.loop.plant`: the Plant seam (reset, step, sense) and the Sensed reading;
- :mod:`~forceqp.loop.kinematic`: the chapter's kinematic plant;
- :mod:`~forceqp.loop.controller`: estimates, reference, box, problem, backend, fallback;
- :mod:`~forceqp.loop.simulator`: plant.sense → controller.step → record → plant.step;
- :mod:`~forceqp.loop.warmup`: load compiled code paths before a timed run;
- :mod:`~forceqp.loop.assemble`: scenario → robot model, plant, controller.
"""

from __future__ import annotations

from .controller import Controller
from .kinematic import KinematicPlant
from .plant import Plant, Sensed
from .simulator import Simulation, run_steps, simulate

__all__ = ["Controller", "KinematicPlant", "Plant", "Sensed", "Simulation", "run_steps", "simulate"]
