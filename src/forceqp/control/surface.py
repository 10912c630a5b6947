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

  (only when ‖ẋ‖ > :data:`SLIDE_MIN_MS`; a step whose commanded normal rate is a sizeable part of
  the motion — |ṡ_r| > :data:`SLIDE_NORMAL_MAX` ‖ẋ‖, ṡ_r of the previous step's reference, the
  tool pressing in or pulling out rather than sliding — is skipped: its ẋ is no sliding
  direction; the test uses the command, not n̂ or n(x), so a wrong estimate cannot freeze it), filtered by a first-order low-pass of time constant
  τ = ``normal_filter_time`` (v ← v + dt/(τ + dt) (u − v), n̂ = v/‖v‖), on steps in the
  contact state (not while landing) with a finite reading of magnitude above ``min_force``;
  otherwise n̂ = n(x), and the filter restarts from n(x) at the next contact. The sliding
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

from ..plants.contact import CYLINDER, SurfaceGeometry

#: Normal estimation methods (``[controller] normal_estimation``).
NORMAL_ESTIMATION = ("model", "force")
#: Tangential tool speed (m/s) below which no sliding direction is removed from the force.
SLIDE_MIN_MS = 1.0e-4
#: A step whose commanded normal rate exceeds this fraction of ‖ẋ‖ is skipped (a normal part
#: v_n of ẋ biases u by about v_n/‖ẋ‖ rad).
SLIDE_NORMAL_MAX = 0.02


@njit(cache=True)
def _force_normal(f, xdot, n_hat, v, a, slide_min, normal_max, normal_rate):
    """One step of the force-based estimate (module docstring) into ``v`` and ``n_hat``;
    False when f has no usable direction (nothing written)."""
    t0, t1, t2 = xdot[0], xdot[1], xdot[2]
    ts = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    u0, u1, u2 = f[0], f[1], f[2]
    if ts > slide_min:
        t0, t1, t2 = t0 / ts, t1 / ts, t2 / ts
        if abs(normal_rate) > normal_max * ts:
            return False
        ft = u0 * t0 + u1 * t1 + u2 * t2
        u0, u1, u2 = u0 - ft * t0, u1 - ft * t1, u2 - ft * t2
    un = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if not un > 0.0:
        return False
    u0, u1, u2 = u0 / un, u1 / un, u2 / un
    v[0] += a * (u0 - v[0])
    v[1] += a * (u1 - v[1])
    v[2] += a * (u2 - v[2])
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

    def transport(self, xdot_d: np.ndarray, s: float) -> None:
        """ẋ_d (on the believed surface, d = R from the centre or axis) carried to the tool's depth:
        its part about the centre or axis scaled by d(x)/R = (R + shift − s)/R (in place; on a
        plane nothing). Without it the tool, s below the path, runs ahead of its angular rate and
        lags by ‖ẋ_d‖ s/(R K_t)."""
        g = self.geometry
        if not g.curved or g.radius <= 0.0:
            return
        scale = (g.radius + self.shift - s) / g.radius
        a = g.axis
        along = (a[0] * xdot_d[0] + a[1] * xdot_d[1] + a[2] * xdot_d[2]) if g.code == CYLINDER else 0.0
        for i in range(3):
            keep = along * a[i]
            xdot_d[i] = keep + scale * (xdot_d[i] - keep)

    def update(self, x: np.ndarray, xdot: np.ndarray, force_vec: np.ndarray, in_contact: bool,
               min_force: float, dt: float, normal_rate: float = 0.0) -> float:
        """s(x) on the believed surface (m); n(x) into :attr:`n_model`, n̂ into :attr:`n_hat`
        (``in_contact``: the contact state, in which the force-based estimate runs;
        ``normal_rate``: ṡ_r of the previous step, m/s)."""
        s = self.geometry.frame(x, self.n_model, self._p, self.shift)
        if not self.from_force:
            self.n_hat[:] = self.n_model
            return s
        f = force_vec
        mag = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        if in_contact and mag > min_force:  # NaN fails
            if not self._started:  # the filter starts from the model's normal
                self._v[:] = self.n_model
                self._started = True
            a = dt / (self.filter_time + dt)
            _force_normal(f, xdot, self.n_hat, self._v, a, SLIDE_MIN_MS, SLIDE_NORMAL_MAX,
                          normal_rate)
            return s
        if not in_contact:
            self._started = False
            self.n_hat[:] = self.n_model
        return s
