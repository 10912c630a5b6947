"""Escape-velocity joint-velocity box of §3.3.1 (the set Ω of eqs. 3.8a and 3.11a).

    ω_min = max(α (θ_min − θ), θ̇_min),     ω_max = min(α (θ_max − θ), θ̇_max),     α > 0.

Inside the angle limits this box contains 0 (when θ̇_min ≤ 0 ≤ θ̇_max) and a joint that
moves at its bound approaches its angle limit no faster than exponentially, with rate α.

Overshoot. With a held velocity over a control period θ can end slightly beyond a limit
(θ > θ_max). Then α (θ_max − θ) < 0 and, once the overshoot exceeds |θ̇_min|/α, the raw box
would be empty (lb > ub). forceqp clamps it so that lb ≤ ub always holds and the joint is
driven back: on a joint where lb > ub, both bounds are set to the escape velocity of that
joint, clipped to the velocity limits,

    lb = ub = clip(α (θ_lim − θ), θ̇_min, θ̇_max),     θ_lim = clip(θ, θ_min, θ_max),

so the joint moves back towards its range as fast as the velocity limits allow. An empty
box never reaches a solver.

Acceleration-level bounds (``[controller] acceleration_bounds``, :func:`acceleration_box`):
"box" intersects the escape box with ω_prev ± ā dt (ā the joint acceleration limits, rad/s²),
"viable" adds the discrete-time position-viability bound; the result is never empty.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def escape_box(theta, theta_min, theta_max, dtheta_min, dtheta_max, alpha, lb, ub):
    """The compiled box (module docstring) written into ``lb``, ``ub`` (float64 arrays of one
    shape, α a float): the per-step form of :func:`escape_velocity_bounds`."""
    for i in range(theta.shape[0]):
        lo = max(alpha * (theta_min[i] - theta[i]), dtheta_min[i])
        hi = min(alpha * (theta_max[i] - theta[i]), dtheta_max[i])
        if lo > hi:  # overshoot beyond a limit: drive the joint back (module docstring)
            th = min(max(theta[i], theta_min[i]), theta_max[i])
            lo = hi = min(max(alpha * (th - theta[i]), dtheta_min[i]), dtheta_max[i])
        lb[i] = lo
        ub[i] = hi


def escape_velocity_bounds(
    theta: np.ndarray,
    theta_min: np.ndarray,
    theta_max: np.ndarray,
    dtheta_min: np.ndarray,
    dtheta_max: np.ndarray,
    alpha: float,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Return (lb, ub), the box Ω on ω at joint angles θ (written into ``lb``/``ub`` if given).

    Args:
        theta: current joint angles θ (rad).
        theta_min, theta_max: joint angle limits (rad).
        dtheta_min, dtheta_max: joint velocity limits (rad/s).
        alpha: escape-velocity gain α (1/s), > 0.
        lb, ub: optional preallocated outputs of shape (n,).
    """
    if lb is None:
        lb = np.empty(len(theta))
    if ub is None:
        ub = np.empty(len(theta))
    escape_box(np.asarray(theta, float), np.asarray(theta_min, float), np.asarray(theta_max, float),
                np.asarray(dtheta_min, float), np.asarray(dtheta_max, float), float(alpha), lb, ub)
    return lb, ub


#: ``[controller] acceleration_bounds`` choices.
ACCELERATION_BOUNDS = ("none", "box", "viable")


@njit(cache=True)
def acceleration_box(omega_prev, accel_max, dt, viable, theta, theta_min, theta_max, alpha, lb, ub):
    """Intersect the escape box [lb, ub] (in place) with the acceleration-level bounds.

    ``box`` (``viable`` False): the command may change by at most ā dt per period,

        ω_prev − ā dt ≤ ω ≤ ω_prev + ā dt,          ω_prev the previous command.

    ``viable`` (True) adds position viability (Del Prete, "Joint position and velocity bounds
    in discrete-time acceleration/torque control of robot manipulators", IEEE RA-L 3(1), 2018;
    Pink's ``AccelerationLimit``): the joint must always be able to keep within its limits
    decelerating at ā. Without the escape box that is ω ≤ √(2ā d) (d = θ_max − θ, the
    continuous-time stopping condition), and after holding ω over one period
    d − ω dt ≥ ω²/(2ā), i.e. ω ≤ −ā dt + √((ā dt)² + 2ā d) in discrete time. The escape box
    (rate α) makes the joint slow down before the limit: following its edge ω = α d takes a
    deceleration α ω = α² d, within ā for d ≤ d* = ā/α² (speed c = ā/α). So the viable set is
    the escape box's edge below d* and, above it, the states that can brake at ā onto the
    edge's point (d*, c): ω² − c² ≤ 2ā (d − ω dt − d*), i.e. (2ā d* = 2c²)

        ω ≤ −ā dt + √((ā dt)² + 2ā d − c²)          for d > d*,

    which tends to the stopping bound above as α → ∞; symmetrically at θ_min. The bound is
    applied where it is inside the escape box; an infinite limit (continuous joint) gives none.

    Never empty: the escape box is the safety constraint and wins. Where the viability bound
    falls below the escape box, or the box misses [ω_prev − ā dt, ω_prev + ā dt], both bounds
    are set to the box's point nearest it.
    """
    for i in range(lb.shape[0]):
        lo, hi = lb[i], ub[i]
        if viable:
            a = accel_max[i]
            adt = a * dt
            c = a / alpha
            dstar = c / alpha
            if math.isfinite(theta_max[i]):
                d = theta_max[i] - theta[i]
                if d > dstar:
                    vhi = -adt + math.sqrt(adt * adt + 2.0 * a * d - c * c)
                    if vhi < lo:
                        hi = lo
                    elif vhi < hi:
                        hi = vhi
            if math.isfinite(theta_min[i]):
                d = theta[i] - theta_min[i]
                if d > dstar:
                    vlo = adt - math.sqrt(adt * adt + 2.0 * a * d - c * c)
                    if vlo > hi:
                        lo = hi
                    elif vlo > lo:
                        lo = vlo
        step = accel_max[i] * dt
        alo, ahi = omega_prev[i] - step, omega_prev[i] + step
        if alo > hi:
            lo = hi
        elif ahi < lo:
            hi = lo
        else:
            lo = max(lo, alo)
            hi = min(hi, ahi)
        lb[i] = lo
        ub[i] = hi
