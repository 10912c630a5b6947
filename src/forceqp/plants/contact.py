"""The contact surface, its spring-damper force, and the force sensor (Remark 3.1, eq. 3.4).

The surface is a plane through ``point`` with unit ``normal`` pointing out of the material
(towards the robot). The signed penetration of the tool tip x is

    s = n · (p₀ − x)        (> 0 inside the surface),     ṡ = −n · ẋ,

The surface seam (:class:`SurfaceGeometry`, kernel :func:`surface_frame`) gives, for a plane, a
sphere or a cylinder, the penetration s(x) (minus the signed distance along the normal), the
unit normal n(x) out of the material and the closest surface point p(x) = x + s n:

* plane (point p₀, normal n): s = n·p₀ − n·x, n(x) = n;
* sphere (centre c, radius R): s = R − ‖x − c‖, n(x) = (x − c)/‖x − c‖;
* cylinder (centre c on the axis, unit axis a, radius R): with r = (I − a aᵀ)(x − c),
  s = R − ‖r‖, n(x) = r/‖r‖.

The tool works on the outside of a sphere or cylinder (a convex part). On the axis (‖r‖ = 0)
the normal is undefined and :func:`surface_frame` returns the shape's ``normal`` there.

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


#: Surface shapes (``[surface] shape``), their codes in the kernels.
SHAPES = ("plane", "sphere", "cylinder")
PLANE, SPHERE, CYLINDER = 0, 1, 2


@njit(cache=True)
def surface_frame(shape: int, offset: float, normal: np.ndarray, center: np.ndarray,
                  axis: np.ndarray, radius: float, x: np.ndarray, n_out: np.ndarray,
                  p_out: np.ndarray) -> float:
    """s(x) = −(signed distance), n(x) into ``n_out``, closest point p = x + s n into ``p_out``
    (module docstring); ``offset`` = n·p₀ for a plane, ``normal`` also the fallback normal on
    a sphere's centre or a cylinder's axis."""
    if shape == PLANE:
        s = offset - (normal[0] * x[0] + normal[1] * x[1] + normal[2] * x[2])
        for i in range(3):
            n_out[i] = normal[i]
    else:
        r0, r1, r2 = x[0] - center[0], x[1] - center[1], x[2] - center[2]
        if shape == CYLINDER:
            ra = r0 * axis[0] + r1 * axis[1] + r2 * axis[2]
            r0, r1, r2 = r0 - ra * axis[0], r1 - ra * axis[1], r2 - ra * axis[2]
        d = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if d > 0.0:
            n_out[0], n_out[1], n_out[2] = r0 / d, r1 / d, r2 / d
        else:
            for i in range(3):
                n_out[i] = normal[i]
        s = radius - d
    for i in range(3):
        p_out[i] = x[i] + s * n_out[i]
    return s


class SurfaceGeometry:
    """One surface's shape (module docstring): ``shape`` in :data:`SHAPES`; a plane by
    ``point`` and unit ``normal``; a sphere by ``center`` and ``radius``; a cylinder by
    ``center``, unit ``axis`` and ``radius`` (``normal``: the fallback normal on the centre or
    axis, and the direction the physics plant's mount slides along)."""

    def __init__(self, shape: str = "plane", point: np.ndarray | None = None,
                 normal: np.ndarray | None = None, center: np.ndarray | None = None,
                 radius: float = 0.0, axis: np.ndarray | None = None) -> None:
        if shape not in SHAPES:
            raise ValueError(f"unknown surface shape {shape!r}; one of {', '.join(SHAPES)}")
        self.shape = shape
        self.code = SHAPES.index(shape)
        self.normal = np.array([0.0, 0.0, 1.0] if normal is None else normal, float)
        self.center = np.zeros(3) if center is None else np.array(center, float)
        self.point = self.center.copy() if point is None else np.array(point, float)
        self.axis = np.array([1.0, 0.0, 0.0] if axis is None else axis, float)
        self.radius = float(radius)
        self.offset = float(self.normal @ self.point)  # n·p₀ (planes)
        self._n, self._p = np.zeros(3), np.zeros(3)

    @property
    def curved(self) -> bool:
        return self.code != PLANE

    def frame(self, x: np.ndarray, n_out: np.ndarray, p_out: np.ndarray, shift: float = 0.0) -> float:
        """s(x), n(x), p(x) (:func:`surface_frame`) with the surface moved by ``shift`` (m) along
        its normal, towards the tool (a plane's offset or a radius grows by it)."""
        return surface_frame(self.code, self.offset + shift, self.normal, self.center, self.axis,
                             self.radius + shift, x, n_out, p_out)

    def penetration(self, x: np.ndarray) -> float:
        """s(x) (m, > 0 inside)."""
        return self.frame(np.asarray(x, float), self._n, self._p)

    def signed_distance(self, x: np.ndarray) -> float:
        """−s(x) (m, > 0 outside the material)."""
        return -self.penetration(x)

    def normal_at(self, x: np.ndarray) -> np.ndarray:
        """n(x) (a new array)."""
        self.frame(np.asarray(x, float), self._n, self._p)
        return self._n.copy()

    def closest_point(self, x: np.ndarray) -> np.ndarray:
        """p(x) = x + s(x) n(x) (a new array)."""
        self.frame(np.asarray(x, float), self._n, self._p)
        return self._p.copy()


@njit(cache=True)
def contact_force(s: float, sdot: float, stiffness: float, damping: float) -> float:
    """F = max(0, k_p s + k_d ṡ) for s > 0, else 0."""
    if s <= 0.0:
        return 0.0
    return max(0.0, stiffness * s + damping * sdot)


class Surface:
    """The true surface: a plane through ``point`` with unit ``normal`` (or the curved
    ``geometry``, :class:`SurfaceGeometry`), stiffness k_p (N/m) and damping k_d (N·s/m), and
    its world-side fault events. The force acts along the true normal at the tool, n(x):
    F = max(0, k_p s + k_d ṡ) with s = s(x), ṡ = −n(x)·ẋ.

    Events (a time of −1 means never): at ``contact_loss_time`` the surface moves away along its
    normal by ``contact_loss_distance`` (m; a sphere or cylinder shrinks by it); from
    ``stiffness_jump_time`` on, k_p is multiplied by ``stiffness_jump_factor``.
    """

    def __init__(self, point: np.ndarray, normal: np.ndarray, stiffness: float, damping: float,
                 contact_loss_time: float = -1.0, contact_loss_distance: float = 0.05,
                 stiffness_jump_time: float = -1.0, stiffness_jump_factor: float = 4.0,
                 geometry: SurfaceGeometry | None = None) -> None:
        self.point = np.asarray(point, float)
        self.normal = np.asarray(normal, float)
        self.geometry = SurfaceGeometry("plane", self.point, self.normal) if geometry is None else geometry
        #: the true normal at the tool of the last :meth:`force` call
        self.normal_now = self.normal.copy()
        self._p = np.zeros(3)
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
        """Return (F, s, ṡ): the true normal force (N), penetration (m) and its rate (m/s);
        the normal at x in :attr:`normal_now`."""
        g = self.geometry
        if not g.curved:
            s, sdot = penetration_and_rate(self.offset_at(t), self.normal, x, xdot)
        else:
            n = self.normal_now
            s = g.frame(x, n, self._p, self.offset_at(t) - self.offset)
            sdot = -(n[0] * xdot[0] + n[1] * xdot[1] + n[2] * xdot[2])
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
