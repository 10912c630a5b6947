"""The controller's belief of the surface and its estimate n̂ of the normal at the tool.

The believed surface is a :class:`~forceqp.plants.contact.SurfaceGeometry` (plane, sphere,
cylinder: ``[surface] point_estimate`` / ``center_estimate``, ``radius_estimate``), moved along
its normal by ``shift`` when the contact recovery finds the contact elsewhere. Per step, at the
tool position x, it gives the believed penetration s(x) and normal n(x).

The normal n̂ used by the admittance (3.9) and the tangential law is

* ``model``: n̂ = n(x), the believed surface's normal at the tool;
* ``force``: the direction of the measured force vector f (the force the surface exerts on the
  tool), with the friction component along the sliding direction removed,

      t̂ = ẋ / ‖ẋ‖,    u = (f − (f·t̂) t̂) / ‖·‖,

  (only when ‖ẋ‖ > :data:`SLIDE_MIN_MS`), filtered by a first-order low-pass of time constant
  τ = ``normal_filter_time`` (v ← v + dt/(τ + dt) (u − v), n̂ = v/‖v‖), on steps in the
  contact state (not while landing) with a finite reading of magnitude above ``min_force``;
  otherwise n̂ = n(x), and the filter restarts from the next contact's first u. The sliding
  direction is the tool's velocity itself, not its projection on the estimated tangent plane:
  with f = F n − μF t in span(n, t), a tilt of n̂ towards t would move P ẋ with it and the
  projected removal would leave that tilt uncorrected, whereas ẋ ⟂ n while the tool slides
  at a constant penetration. While landing the tool moves along the normal (ẋ is no sliding
  direction), hence the model's normal there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..plants.contact import SurfaceGeometry

#: Normal estimation methods (``[controller] normal_estimation``).
NORMAL_ESTIMATION = ("model", "force")
#: Tangential tool speed (m/s) below which no sliding direction is removed from the force.
SLIDE_MIN_MS = 1.0e-4


@njit(cache=True)
def _force_normal(f, xdot, n_hat, v, a, started, slide_min):
    """One step of the force-based estimate (module docstring) into ``v`` and ``n_hat``;
    False when f has no usable direction (nothing written)."""
    t0, t1, t2 = xdot[0], xdot[1], xdot[2]
    ts = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    u0, u1, u2 = f[0], f[1], f[2]
    if ts > slide_min:
        t0, t1, t2 = t0 / ts, t1 / ts, t2 / ts
        ft = u0 * t0 + u1 * t1 + u2 * t2
        u0, u1, u2 = u0 - ft * t0, u1 - ft * t1, u2 - ft * t2
    un = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if not un > 0.0:
        return False
    u0, u1, u2 = u0 / un, u1 / un, u2 / un
    if started:
        v[0] += a * (u0 - v[0])
        v[1] += a * (u1 - v[1])
        v[2] += a * (u2 - v[2])
    else:
        v[0], v[1], v[2] = u0, u1, u2
    vv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    n_hat[0], n_hat[1], n_hat[2] = v[0] / vv, v[1] / vv, v[2] / vv
    return True


class BelievedSurface:
    """The believed surface and n̂ (module docstring).

    Args:
        geometry: the believed shape.
        estimation: ``"model"`` or ``"force"``.
        filter_time: τ of the force-based estimate (s).
    """

    def __init__(self, geometry: SurfaceGeometry, estimation: str = "model",
                 filter_time: float = 0.02) -> None:
        if estimation not in NORMAL_ESTIMATION:
            raise ValueError(f"normal_estimation must be one of {', '.join(NORMAL_ESTIMATION)}, "
                             f"got {estimation!r}")
        self.geometry = geometry
        self.from_force = estimation == "force"
        self.filter_time = float(filter_time)
        #: True when s, n are evaluated at the tool each step (a curved surface or n̂ from force);
        #: False: the plane of the chapter, the admittance's constant n and offset
        self.per_step = geometry.curved or self.from_force
        self.n_model = geometry.normal.copy()
        self.n_hat = geometry.normal.copy()
        self._p, self._v = np.zeros(3), np.zeros(3)
        self.reset()

    def reset(self) -> None:
        self.shift = 0.0
        self.n_model[:] = self.geometry.normal
        self.n_hat[:] = self.geometry.normal
        self._started = False

    def update(self, x: np.ndarray, xdot: np.ndarray, force_vec: np.ndarray, in_contact: bool,
               min_force: float, dt: float) -> float:
        """s(x) on the believed surface (m); n(x) into :attr:`n_model`, n̂ into :attr:`n_hat`
        (``in_contact``: the contact state, in which the force-based estimate runs)."""
        s = self.geometry.frame(x, self.n_model, self._p, self.shift)
        if not self.from_force:
            self.n_hat[:] = self.n_model
            return s
        f = force_vec
        mag = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        if in_contact and mag > min_force:  # NaN fails
            a = dt / (self.filter_time + dt)
            if _force_normal(f, xdot, self.n_hat, self._v, a, self._started, SLIDE_MIN_MS):
                self._started = True
            return s
        if not in_contact:
            self._started = False
            self.n_hat[:] = self.n_model
        return s
