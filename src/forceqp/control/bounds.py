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
"""

from __future__ import annotations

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
