"""The chapter's plant (§3.4): joint velocities applied exactly, a spring-damper plane.

    θ_{k+1} = θ_k + dt ω_k        (the command is held over the period),

sensing at θ_k on the true arm p: x_k = x(θ_k, p), ẋ_k = J(θ_k, p) ω_{k−1} = Y(θ_k, ω_{k−1}) p
(θ̇ is the last command), the true force F_k = max(0, k_p s_k + k_d ṡ_k) for s_k > 0
(:class:`~forceqp.plants.contact.Surface`: a plane, sphere or cylinder, s_k and ṡ_k along
the true normal n(x_k)) and its reading (:class:`~forceqp.plants.contact.ForceSensor`); the
tool is a point without friction, so the reading's vector is F_meas n(x_k).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .contact import ForceSensor, Surface
from ..robots.base import RobotModel
from .base import Plant, Sensed

#: A joint angle beyond this (rad) counts as a runaway state.
RUNAWAY_RAD = 1.0e3


@njit(cache=True)
def _advance(theta, dtheta, omega, dt, limit):
    """θ ← θ + dt ω and θ̇ ← ω in place; False if ω is not finite (nothing written) or |θ| > limit."""
    for i in range(theta.shape[0]):
        if not np.isfinite(omega[i]):
            return False
    ok = True
    for i in range(theta.shape[0]):
        theta[i] += dt * omega[i]
        dtheta[i] = omega[i]
        if abs(theta[i]) > limit:
            ok = False
    return ok


class KinematicPlant(Plant):
    """The ideal velocity-controlled arm pressing on a spring-damper plane.

    Args:
        robot: the arm's kinematics (its own instance: the controller has another).
        params: the true kinematic parameters p of the arm.
        surface: the true surface (with its fault events).
        sensor: the force sensor (with its faults).
    """

    def __init__(self, robot: RobotModel, params: np.ndarray, surface: Surface,
                 sensor: ForceSensor) -> None:
        self.robot = robot
        self.n = robot.n
        self.params = np.array(params, float)
        self.surface = surface
        self.sensor = sensor
        self._sensed = Sensed(robot.n)
        self._Y = np.zeros((3, robot.n_params))
        self._k, self._dt, self._t0 = 0, 0.0, 0.0

    def reset(self, theta0: np.ndarray, dtheta0: np.ndarray | None = None) -> None:
        s = self._sensed
        s.theta[:] = theta0
        s.dtheta[:] = 0.0 if dtheta0 is None else dtheta0
        self._k, self._dt, self._t0 = 0, 0.0, 0.0
        self.sensor.reset()

    def step(self, omega: np.ndarray, dt: float) -> bool:
        s = self._sensed
        if dt != self._dt:  # a new period: the clock continues from the current time
            self._t0, self._k, self._dt = self._time(), 0, dt
        ok = _advance(s.theta, s.dtheta, omega, dt, RUNAWAY_RAD)
        self._k += 1
        return ok

    def _time(self) -> float:
        """t = t0 + k dt (exact multiples of a constant dt, as the chapter's t_k = k dt)."""
        return self._t0 + self._k * self._dt if self._dt else 0.0

    def sense(self) -> Sensed:
        s, robot, Y = self._sensed, self.robot, self._Y
        t = self._time()
        s.t = t
        robot.update(s.theta)
        robot.position_at(self.params, s.x)
        s.R[:] = robot.rotation()
        robot.regressor(s.dtheta, Y)
        np.dot(Y, self.params, out=s.xdot)
        s.force_true = self.surface.force(s.x, s.xdot, t)[0]
        s.force = self.sensor.measure(s.force_true, t)
        np.multiply(self.surface.normal_now, s.force, out=s.force_vec)
        return s
