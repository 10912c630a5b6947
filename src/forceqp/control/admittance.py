"""Outer loop: the estimated reference velocity ẋ̂_r of eq. (3.9), as decided in NOTES.md.

Along the surface normal n (admittance, with the signed penetration s = n·(p₀ − x), s_d = 0):

    ṡ_r = (F_d − K̂p s) / K̂d            → settles at s = F_d/K̂p, i.e. F = F_d when K̂p = k_p,

and ṡ = −n·ẋ, so the normal part of the Cartesian reference is −n ṡ_r. Out of contact
(s < 0) the same law pushes towards the surface. The plane is the controller's belief,
n·p = ``offset`` (moved by the contact recovery), and with surface-offset estimation s is
measured from the believed plane shifted by the estimate δ̂: s = offset + δ̂ − n·x. While the
controller searches for a lost contact the normal rate is the search speed instead,
ṡ_r = v_search (a motion along −n). With a guarded approach, in approach and landing,
|ṡ_r| ≤ v_a (:mod:`forceqp.control.recovery`). On a curved surface, or with the normal
estimated from the force, n and the offset are set per step by the controller
(:mod:`forceqp.control.surface`): n = n̂ at the tool and offset = s(x) + n̂·x, so that
s = offset − n̂·x is the believed penetration. In the tangent plane (P_t = I − n nᵀ):

    ẋ_t = P_t (ẋ_d + K_t (x_d − x))

(on a curved surface with ẋ_d carried to the tool's depth, :meth:`forceqp.control.surface.BelievedSurface.transport`).

Orientation (6-row "pose" task): ω_r = K_o · log(R_d Rᵀ) (world-frame rotation vector from the
current to the desired orientation; R_d is held at the initial orientation). The task reference
is b = [ẋ_r; ω_r] (6 rows) or ẋ_r (3 rows, "position").
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numba import njit


@njit(cache=True)
def _reference(b, n, offset, k_t, k_o, x, x_d, xdot_d, ori_err, force_d, kp_hat, kd_hat,
               search_rate, rate_limit):
    """b[:3] = P_t(ẋ_d + K_t(x_d − x)) − n ṡ_r, ṡ_r = (F_d − K̂p s)/K̂d clipped to
    ±``rate_limit`` (or ``search_rate`` when it is > 0); b[3:] = K_o ori_err."""
    if search_rate > 0.0:
        sdot_r = search_rate
    else:
        s = offset - (n[0] * x[0] + n[1] * x[1] + n[2] * x[2])
        sdot_r = (force_d - kp_hat * s) / kd_hat
        if sdot_r > rate_limit:
            sdot_r = rate_limit
        elif sdot_r < -rate_limit:
            sdot_r = -rate_limit
    v0 = xdot_d[0] + k_t * (x_d[0] - x[0])
    v1 = xdot_d[1] + k_t * (x_d[1] - x[1])
    v2 = xdot_d[2] + k_t * (x_d[2] - x[2])
    vn = n[0] * v0 + n[1] * v1 + n[2] * v2
    b[0] = v0 - vn * n[0] - sdot_r * n[0]
    b[1] = v1 - vn * n[1] - sdot_r * n[1]
    b[2] = v2 - vn * n[2] - sdot_r * n[2]
    if b.shape[0] == 6:
        b[3] = k_o * ori_err[0]
        b[4] = k_o * ori_err[1]
        b[5] = k_o * ori_err[2]


class AdmittanceReference:
    """Computes b = ẋ̂_r (3 or 6 rows) per step into a preallocated vector."""

    def __init__(self, normal: np.ndarray, plane_offset: float, tangential_gain: float,
                 orientation_gain: float, rows: int) -> None:
        self.n = np.array(normal, float)  # the controller's own copy (set per step on a curved surface)
        self.offset = float(plane_offset)  # n·p₀ of the believed plane (moved by recovery)
        self.P_t = np.eye(3) - np.outer(self.n, self.n)
        self.k_t = float(tangential_gain)
        self.k_o = float(orientation_gain)
        self.rows = rows
        self.b = np.zeros(rows)
        self.ori_err = np.zeros(3)

    def penetration(self, x: np.ndarray, delta: float = 0.0) -> float:
        """s = n·p₀ + δ̂ − n·x on the believed plane shifted by δ̂ (m)."""
        return self.offset + delta - float(self.n @ x)

    def normal_rate(self, s: float, force_d: float, kp_hat: float, kd_hat: float) -> float:
        """ṡ_r = (F_d − K̂p s)/K̂d (m/s), eq. (3.9) along the normal."""
        return (force_d - kp_hat * s) / kd_hat

    def compute(self, x: np.ndarray, x_d: np.ndarray, xdot_d: np.ndarray, R: np.ndarray,
                R_d: np.ndarray, force_d: float, kp_hat: float, kd_hat: float,
                delta: float = 0.0, search_rate: float = 0.0,
                rate_limit: float = math.inf) -> np.ndarray:
        """Return b (written in place in ``self.b``); also sets ``self.ori_err`` = log(R_d Rᵀ).

        ``delta``: the surface-offset estimate δ̂ (m); ``search_rate`` > 0: the normal rate
        ṡ_r while searching (m/s), replacing (3.9)'s; ``rate_limit``: the bound on |ṡ_r| (m/s,
        the guarded approach's v_a)."""
        self.ori_err[:] = pin.log3(R_d @ R.T)
        _reference(self.b, self.n, self.offset + delta, self.k_t, self.k_o, x, x_d, xdot_d,
                   self.ori_err, force_d, kp_hat, kd_hat, search_rate, rate_limit)
        return self.b
