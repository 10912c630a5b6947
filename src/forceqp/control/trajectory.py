"""Desired paths x_d(t), ẋ_d(t) on the surface and desired force profiles F_d(t) (§3.4).

Paths (orientation is held at its initial value in the "pose" task):

- ``points``: piecewise-constant targets, x_d(t) = p_i for t_i ≤ t < t_{i+1}, ẋ_d = 0.
- ``circle``: x_d = c + r (cos(ωt) u + sin(ωt) v).
- ``rhodonea``: x_d = c + sin(kωt) (A_u cos(ωt) u + A_v sin(ωt) v).

On a curved believed surface (sphere, cylinder) any path is projected onto it along its normal
(:class:`ProjectedPath`): x_p = p(x_d), the closest surface point, and ẋ_p = dp/dx · ẋ_d; a
circle around a sphere's axis becomes a circle of latitude.

Force profiles: ``constant`` F_d = value; ``sine`` F_d = offset + amplitude · sin(ωt).
Each object is built once per run and evaluated per step without allocation beyond the
returned small arrays (``out`` buffers may be passed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..plants.contact import CYLINDER, SurfaceGeometry, surface_frame


@njit(cache=True)
def _combine(x_out, v_out, c, u, v, a_u, a_v, da_u, da_v):
    """x = c + a_u u + a_v v,  ẋ = da_u u + da_v v."""
    for i in range(3):
        x_out[i] = c[i] + a_u * u[i] + a_v * v[i]
        v_out[i] = da_u * u[i] + da_v * v[i]


class Path:
    """A desired path x_d(t), ẋ_d(t) on the surface (base of the three path types)."""

    type: str = ""

    def evaluate(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:  # pragma: no cover
        """Write x_d(t) (m) into ``x_out`` and ẋ_d(t) (m/s) into ``v_out``."""
        raise NotImplementedError

    def segment_starts(self) -> np.ndarray:
        """Start times (s) of the path's segments: target switches for points, else [0]."""
        return np.array([0.0])

    def position(self, t: float) -> np.ndarray:
        x, v = np.empty(3), np.empty(3)
        self.evaluate(t, x, v)
        return x

    def velocity(self, t: float) -> np.ndarray:
        x, v = np.empty(3), np.empty(3)
        self.evaluate(t, x, v)
        return v


@dataclass(frozen=True, eq=False)
class PointsPath(Path):
    """Piecewise-constant targets: x_d(t) = points[i] for times[i] ≤ t < times[i+1], ẋ_d = 0.

    ``points`` is (k, 3) in m, ``times`` (k,) in s, starting at 0 and increasing.
    """

    points: np.ndarray
    times: np.ndarray
    type = "points"

    def segment_index(self, t: float) -> int:
        """Index of the target active at t."""
        return max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)

    def segment_starts(self) -> np.ndarray:
        return np.asarray(self.times, float)

    def evaluate(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:
        x_out[:] = self.points[self.segment_index(t)]
        v_out[:] = 0.0


@dataclass(frozen=True, eq=False)
class CirclePath(Path):
    """x_d = c + r (cos(ωt) u + sin(ωt) v), with in-plane unit axes u ⟂ v."""

    center: np.ndarray
    radius: float
    omega: float
    u: np.ndarray
    v: np.ndarray
    type = "circle"

    def evaluate(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:
        w, r = self.omega, self.radius
        c, s = math.cos(w * t), math.sin(w * t)
        _combine(x_out, v_out, self.center, self.u, self.v, r * c, r * s, -r * w * s, r * w * c)


@dataclass(frozen=True, eq=False)
class RhodoneaPath(Path):
    """x_d = c + sin(kωt) (A_u cos(ωt) u + A_v sin(ωt) v) (a rose with parameter k)."""

    center: np.ndarray
    amplitude_u: float
    amplitude_v: float
    omega: float
    petals_k: float
    u: np.ndarray
    v: np.ndarray
    type = "rhodonea"

    def evaluate(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:
        w, k, au, av = self.omega, self.petals_k, self.amplitude_u, self.amplitude_v
        c, s = math.cos(w * t), math.sin(w * t)
        g, dg = math.sin(k * w * t), k * w * math.cos(k * w * t)
        a_u, a_v = g * au * c, g * av * s
        da_u = dg * au * c - g * au * w * s
        da_v = dg * av * s + g * av * w * c
        _combine(x_out, v_out, self.center, self.u, self.v, a_u, a_v, da_u, da_v)


@njit(cache=True)
def _project(shape, offset, normal, center, axis, radius, x, v, n):
    """x ← p(x), v ← dp/dx v on the surface (sphere: (R/d)(I − n nᵀ) v; cylinder: the axial part
    of v kept, the rest scaled the same way), d the distance from the centre or axis."""
    s = surface_frame(shape, offset, normal, center, axis, radius, x, n, x)
    d = radius - s
    scale = radius / d if d > 0.0 else 1.0
    vn = n[0] * v[0] + n[1] * v[1] + n[2] * v[2]
    va = 0.0
    if shape == CYLINDER:
        va = axis[0] * v[0] + axis[1] * v[1] + axis[2] * v[2]
    for i in range(3):
        a_i = va * axis[i] if shape == CYLINDER else 0.0
        v[i] = a_i + scale * (v[i] - vn * n[i] - a_i)


class ProjectedPath(Path):
    """A path projected onto a (believed) curved surface along its normal (module docstring):
    x_p = p(x_d), ẋ_p = dp/dx · ẋ_d, for the ``base`` path's x_d, ẋ_d."""

    def __init__(self, base: Path, surface: SurfaceGeometry) -> None:
        self.base, self.surface = base, surface
        self.type = base.type
        self._n = np.zeros(3)

    def segment_starts(self) -> np.ndarray:
        return self.base.segment_starts()

    def evaluate(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:
        self.base.evaluate(t, x_out, v_out)
        g = self.surface
        _project(g.code, g.offset, g.normal, g.center, g.axis, g.radius, x_out, v_out, self._n)


class ForceProfile:
    """A desired normal force F_d(t) (N)."""

    type: str = ""

    def __call__(self, t: float) -> float:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class ConstantForce(ForceProfile):
    """F_d = value."""

    value: float
    type = "constant"

    def __call__(self, t: float) -> float:
        return self.value


@dataclass(frozen=True, eq=False)
class SineForce(ForceProfile):
    """F_d = offset + amplitude · sin(ω t)."""

    offset: float
    amplitude: float
    omega: float
    type = "sine"

    def __call__(self, t: float) -> float:
        if self.amplitude == 0.0:
            return self.offset
        return self.offset + self.amplitude * math.sin(self.omega * t)
