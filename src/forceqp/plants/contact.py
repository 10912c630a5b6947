"""The contact surface, its spring-damper force, and the force sensor (Remark 3.1, eq. 3.4).

The surface is a plane through ``point`` with unit ``normal`` pointing out of the material
(towards the robot). The signed penetration of the tool tip x is

    s = n · (p₀ − x)        (> 0 inside the surface),     ṡ = −n · ẋ,

and the contact force along the normal is a spring-damper that never pulls:

    F = max(0, k_p s + k_d ṡ)   if s > 0,      F = 0 otherwise.

:class:`ForceSensor` turns the true force into the measured one; noise, bias and dropout
(NaN readings) come from the scenario's ``[faults]`` table. :class:`Surface` also carries the
world-side faults: loss of contact (the plane moves away along n) and a stiffness jump.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit



@njit(cache=True)
def penetration_and_rate(offset: float, normal: np.ndarray, x: np.ndarray, xdot: np.ndarray):
    """(s, ṡ) = (n·p₀ − n·x, −n·ẋ) for the plane n·p = offset."""
    nx = normal[0] * x[0] + normal[1] * x[1] + normal[2] * x[2]
    nv = normal[0] * xdot[0] + normal[1] * xdot[1] + normal[2] * xdot[2]
    return offset - nx, -nv


@njit(cache=True)
def contact_force(s: float, sdot: float, stiffness: float, damping: float) -> float:
    """F = max(0, k_p s + k_d ṡ) for s > 0, else 0."""
    if s <= 0.0:
        return 0.0
    return max(0.0, stiffness * s + damping * sdot)


class Surface:
    """The true surface: a plane through ``point`` with unit ``normal``, stiffness k_p (N/m) and
    damping k_d (N·s/m), and its world-side fault events.

    Events (a time of −1 means never): at ``contact_loss_time`` the plane moves away along its
    normal by ``contact_loss_distance`` (m); from ``stiffness_jump_time`` on, k_p is multiplied
    by ``stiffness_jump_factor``.
    """

    def __init__(self, point: np.ndarray, normal: np.ndarray, stiffness: float, damping: float,
                 contact_loss_time: float = -1.0, contact_loss_distance: float = 0.05,
                 stiffness_jump_time: float = -1.0, stiffness_jump_factor: float = 4.0) -> None:
        self.point = np.asarray(point, float)
        self.normal = np.asarray(normal, float)
        self.offset = float(self.normal @ self.point)  # n·p₀
        self.stiffness = float(stiffness)
        self.damping = float(damping)
        self._loss_t, self._loss_d = float(contact_loss_time), float(contact_loss_distance)
        self._jump_t, self._jump_k = float(stiffness_jump_time), float(stiffness_jump_factor)

    def offset_at(self, t: float) -> float:
        """n·p₀(t): p₀ moves by −distance·n after a contact-loss fault."""
        if 0.0 <= self._loss_t <= t:
            return self.offset - self._loss_d
        return self.offset

    def penetration(self, x: np.ndarray, t: float = 0.0) -> float:
        """s = n·(p₀(t) − x) (m)."""
        return self.offset_at(t) - float(self.normal @ x)

    def stiffness_at(self, t: float) -> float:
        if 0.0 <= self._jump_t <= t:
            return self.stiffness * self._jump_k
        return self.stiffness

    def force(self, x: np.ndarray, xdot: np.ndarray, t: float = 0.0) -> tuple[float, float, float]:
        """Return (F, s, ṡ): the true normal force (N), penetration (m) and its rate (m/s)."""
        s, sdot = penetration_and_rate(self.offset_at(t), self.normal, x, xdot)
        return contact_force(s, sdot, self.stiffness_at(t), self.damping), s, sdot


class ForceSensor:
    """Measured normal force: F_meas = F + bias + noise (Gaussian, σ = ``noise_std``, seeded),
    NaN during the dropout window [dropout_start, dropout_start + dropout_duration)."""

    def __init__(self, noise_std: float = 0.0, bias: float = 0.0, dropout_start: float = -1.0,
                 dropout_duration: float = 0.0, seed: int = 0) -> None:
        self.noise_std = float(noise_std)
        self.bias = float(bias)
        self._drop = (float(dropout_start), float(dropout_start) + float(dropout_duration))
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence from the seed."""
        self._rng = np.random.default_rng(self.seed)

    def measure(self, force_true: float, t: float) -> float:
        if self._drop[0] >= 0.0 and self._drop[0] <= t < self._drop[1]:
            return math.nan
        out = force_true + self.bias
        if self.noise_std > 0.0:
            out += self.noise_std * float(self._rng.standard_normal())
        return out
