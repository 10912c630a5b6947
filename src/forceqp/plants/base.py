"""The plant seam: what the loop asks of the world the controller acts on.

A :class:`Plant` holds the true arm, the true surface and the sensors. Per control period the
loop reads :meth:`Plant.sense`, hands the reading to the controller, and applies the
controller's joint-velocity command with :meth:`Plant.step`, held over the period. The first
implementation is the chapter's idealisation (:class:`~forceqp.plants.kinematic.KinematicPlant`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Sensed:
    """One reading of the plant, written in place by :meth:`Plant.sense` (no allocation per step).

    Attributes:
        t: the plant's time (s).
        theta, dtheta: joint angles (rad) and joint velocities (rad/s), shape (n,).
        x, xdot: the tool's true position (m) and linear velocity (m/s) in the world frame.
        R: the tool's true rotation (3×3).
        force: the force sensor's normal reading (N; NaN when the sensor gives nothing).
        force_true: the true normal contact force (N), for the record only.
        force_vec: the force sensor's reading as a world-frame vector (N): the force the
            surface exerts on the tool (normal and friction parts); NaN when the sensor gives
            nothing or the reading has no vector.
    """

    __slots__ = ("t", "theta", "dtheta", "x", "xdot", "R", "force", "force_true", "force_vec")

    def __init__(self, n: int) -> None:
        self.t = 0.0
        self.theta = np.zeros(n)
        self.dtheta = np.zeros(n)
        self.x = np.zeros(3)
        self.xdot = np.zeros(3)
        self.R = np.eye(3)
        self.force = 0.0
        self.force_true = 0.0
        self.force_vec = np.zeros(3)


class Plant(ABC):
    """The world: ``reset`` to an initial state, ``step`` a command over dt, ``sense`` it.

    Attributes:
        n: number of joints the plant expects in a command.
        measures_velocity: True when ``Sensed.dtheta`` is a measurement (a physics plant) rather
            than the last command held (the kinematic plant); the trace's velocity_violation
            then checks the measured θ̇.
    """

    n: int
    measures_velocity: bool = False

    @abstractmethod
    def reset(self, theta0: np.ndarray, dtheta0: np.ndarray | None = None) -> None:
        """Put the arm at θ0 with velocity θ̇0 (0 if None), the clock at 0, the faults re-armed."""

    @abstractmethod
    def step(self, omega: np.ndarray, dt: float) -> bool:
        """Apply the joint-velocity command ω (rad/s) over dt (s); False when ω is not finite
        (the state is then left as it was) or the state ran away."""

    @abstractmethod
    def sense(self) -> Sensed:
        """The reading at the current time (the same :class:`Sensed` object every call)."""
