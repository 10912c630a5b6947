"""Desired paths x_d(t), ẋ_d(t) on the surface and desired force profiles F_d(t) (§3.4).

Paths (orientation is held at its initial value in the "pose" task):

- ``points``: piecewise-constant targets, x_d(t) = p_i for t_i ≤ t < t_{i+1}, ẋ_d = 0.
- ``circle``: x_d = c + r (cos(ωt) u + sin(ωt) v).
- ``rhodonea``: x_d = c + sin(kωt) (A_u cos(ωt) u + A_v sin(ωt) v).

Force profiles: ``constant`` F_d = value; ``sine`` F_d = offset + amplitude · sin(ωt).
Each object is built once per run and evaluated per step without allocation beyond the
returned small arrays (``out`` buffers may be passed).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .scenario import ForceSpec, PathSpec


@njit(cache=True)
def _combine(x_out, v_out, c, u, v, a_u, a_v, da_u, da_v):
    """x = c + a_u u + a_v v,  ẋ = da_u u + da_v v."""
    for i in range(3):
        x_out[i] = c[i] + a_u * u[i] + a_v * v[i]
        v_out[i] = da_u * u[i] + da_v * v[i]


class Path:
    """Desired position and velocity on the surface, from a :class:`PathSpec`."""

    def __init__(self, spec: PathSpec) -> None:
        self.type = spec.type
        p = spec.params
        if self.type == "points":
            self._points = np.asarray(p["points"], float)
            self._times = np.asarray(p["times"], float)
        else:
            self._c = np.asarray(p["center"], float)
            self._u = np.asarray(p["u"], float)
            self._v = np.asarray(p["v"], float)
            self._w = float(p["omega"])
            if self.type == "circle":
                self._au = self._av = float(p["radius"])
                self._k = 0.0
            else:
                self._au, self._av = float(p["amplitude_u"]), float(p["amplitude_v"])
                self._k = float(p["petals_k"])

    def segment_index(self, t: float) -> int:
        """Index of the target active at t ("points"); 0 for curves."""
        if self.type != "points":
            return 0
        return max(int(np.searchsorted(self._times, t, side="right")) - 1, 0)

    def evaluate(self, t: float, x_out: np.ndarray, v_out: np.ndarray) -> None:
        """Write x_d(t) (m) into ``x_out`` and ẋ_d(t) (m/s) into ``v_out``."""
        if self.type == "points":
            x_out[:] = self._points[self.segment_index(t)]
            v_out[:] = 0.0
            return
        w = self._w
        c, s = math.cos(w * t), math.sin(w * t)
        if self.type == "circle":
            a_u, a_v = self._au * c, self._av * s
            da_u, da_v = -self._au * w * s, self._av * w * c
        else:
            k = self._k
            g, dg = math.sin(k * w * t), k * w * math.cos(k * w * t)
            a_u, a_v = g * self._au * c, g * self._av * s
            da_u = dg * self._au * c - g * self._au * w * s
            da_v = dg * self._av * s + g * self._av * w * c
        _combine(x_out, v_out, self._c, self._u, self._v, a_u, a_v, da_u, da_v)

    def position(self, t: float) -> np.ndarray:
        x, v = np.empty(3), np.empty(3)
        self.evaluate(t, x, v)
        return x

    def velocity(self, t: float) -> np.ndarray:
        x, v = np.empty(3), np.empty(3)
        self.evaluate(t, x, v)
        return v


class ForceProfile:
    """Desired normal force F_d(t) (N), from a :class:`ForceSpec`."""

    def __init__(self, spec: ForceSpec) -> None:
        self.type = spec.type
        p = spec.params
        if self.type == "constant":
            self._offset, self._amp, self._w = float(p["value"]), 0.0, 0.0
        else:
            self._offset, self._amp, self._w = float(p["offset"]), float(p["amplitude"]), float(p["omega"])

    def __call__(self, t: float) -> float:
        if self._amp == 0.0:
            return self._offset
        return self._offset + self._amp * math.sin(self._w * t)
