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

from .scenario import FaultSpec, SurfaceSpec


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
    """The true surface: geometry, stiffness k_p and damping k_d (with their fault events)."""

    def __init__(self, spec: SurfaceSpec, faults: FaultSpec | None = None) -> None:
        self.point = np.asarray(spec.point, float)
        self.normal = np.asarray(spec.normal, float)
        self.offset = float(self.normal @ self.point)  # n·p₀
        self.stiffness = float(spec.stiffness)
        self.damping = float(spec.damping)
        f = faults or FaultSpec()
        self._loss_t, self._loss_d = f.contact_loss_time, f.contact_loss_distance
        self._jump_t, self._jump_k = f.stiffness_jump_time, f.stiffness_jump_factor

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
    """Measured normal force: F_meas = F + bias + noise, NaN during a dropout window."""

    def __init__(self, faults: FaultSpec | None = None) -> None:
        f = faults or FaultSpec()
        self.noise_std = f.force_noise_std
        self.bias = f.force_bias
        self._drop = (f.dropout_start, f.dropout_start + f.dropout_duration)
        self._rng = np.random.default_rng(f.seed)

    def measure(self, force_true: float, t: float) -> float:
        if self._drop[0] >= 0.0 and self._drop[0] <= t < self._drop[1]:
            return math.nan
        out = force_true + self.bias
        if self.noise_std > 0.0:
            out += self.noise_std * float(self._rng.standard_normal())
        return out
