"""Adaptation laws (3.11c) and (3.11d), outside any solver and shared by all backends.

Interaction parameters Ŵ = [K̂p, K̂d] (3.11c, sign and η as decided in NOTES.md). The law is
the gradient of the force prediction error:

    dŴ/dt = −Γ₁ η (Ŵᵀη − F),

with the measured regressor η = [s, ṡ] (``eta="measured"``, default) so that F = Wᵀη holds
in contact and V₁ = ½ W̃ᵀΓ₁⁻¹W̃ obeys dV₁/dt = −(W̃ᵀη)² ≤ 0. With the chapter's printed
η = [s, ṡ_r] (``eta="printed"``, ṡ_r the commanded normal rate) Ŵᵀη = F_d by construction and
the same formula is the printed dŴ/dt = −Γ₁ η (F_d − F). Out of contact there is no force
information: the law is gated to steps with F > 0 and s > 0 (NOTES.md).

Link lengths â (3.11d), the gradient of the velocity prediction error (position rows):

    dâ/dt = −Γ₂ Yᵀ (J(θ, â) ω − ẋ) = −Γ₂ Yᵀ (Y â − ẋ),     V₂ = ½ ãᵀΓ₂⁻¹ã,  dV₂/dt = −|Y ã|² ≤ 0,

using J(θ, â) ω = Y(θ, ω) â (3.3) and the measured task velocity ẋ.

Integration over one step of length dt, signals frozen (exact flow of a linear ODE, so it is
unconditionally stable however large Γ·|η|²·dt is; explicit Euler diverges at impact):

- Ŵ: the prediction error e = ηᵀŴ − F decays as e₀ e^{−c t}, c = ηᵀΓ₁η, hence
  Ŵ⁺ = Ŵ − Γ₁ η e₀ · (1 − e^{−c dt})/c   (→ Γ₁ η e₀ dt as c → 0).
- â: with K = Y Γ₂ Yᵀ = Q Λ Qᵀ (3×3), â⁺ = â − Γ₂ Yᵀ Q φ(Λ) Qᵀ e₀, e₀ = Y â − ẋ,
  φ(λ) = (1 − e^{−λ dt})/λ (→ dt as λ → 0); evaluated by its Taylor series when ‖K dt‖ is
  small, by the eigen-decomposition otherwise (:func:`length_flow`).

Both flows move the estimate towards the least-squares fit and never overshoot it. After each
step the estimates are projected onto their documented positive ranges (``stiffness_range``,
``damping_range``, ``length_range``): K̂d never reaches 0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _phi(c: float, dt: float) -> float:
    """(1 − e^{−c dt})/c, with its limit dt at c → 0."""
    x = c * dt
    if x < 1e-8:
        return dt * (1.0 - 0.5 * x)
    return -math.expm1(-x) / c


@njit(cache=True)
def force_flow(W: np.ndarray, gamma: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               eta0: float, eta1: float, force: float, dt: float) -> None:
    """Ŵ ← exact flow of dŴ/dt = −Γ₁η(Ŵᵀη − F) over dt (η, F frozen), then projection."""
    e0 = W[0] * eta0 + W[1] * eta1 - force
    c = gamma[0] * eta0 * eta0 + gamma[1] * eta1 * eta1
    k = e0 * _phi(c, dt)
    W[0] = min(max(W[0] - gamma[0] * eta0 * k, lo[0]), hi[0])
    W[1] = min(max(W[1] - gamma[1] * eta1 * k, lo[1]), hi[1])


@njit(cache=True)
def length_flow(a: np.ndarray, gamma: np.ndarray, lo: np.ndarray, hi: np.ndarray, Y: np.ndarray,
                xdot: np.ndarray, dt: float) -> None:
    """â ← exact flow of dâ/dt = −Γ₂Yᵀ(Yâ − ẋ) over dt (Y, ẋ frozen), then projection of each
    â_i onto [lo_i, hi_i] (any parameter count: Y is 3 × len(â)).

    â⁺ = â − Γ₂Yᵀ · dt φ₁(−K dt) e₀ with K = YΓ₂Yᵀ, e₀ = Yâ − ẋ, φ₁(z) = (e^z − 1)/z. For
    ‖K dt‖ < 1/2 (the usual case at 1 kHz) φ₁ is summed as its Taylor series on the vector
    e₀ (16 terms: truncation < 1e-17 relative); otherwise through the eigen-decomposition.
    """
    m = a.shape[0]
    GYt = np.empty((m, 3))
    for i in range(m):
        for r in range(3):
            GYt[i, r] = gamma[i] * Y[r, i]
    e0 = np.empty(3)
    for r in range(3):
        acc = -xdot[r]
        for i in range(m):
            acc += Y[r, i] * a[i]
        e0[r] = acc
    K = np.empty((3, 3))
    norm2 = 0.0
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for i in range(m):
                acc += Y[r, i] * GYt[i, c]
            K[r, c] = acc * dt
            norm2 += K[r, c] * K[r, c]
    w = np.empty(3)
    if norm2 < 0.25:
        term = e0.copy()
        w[:] = e0
        nxt = np.empty(3)
        for j in range(1, 17):
            for r in range(3):
                nxt[r] = -(K[r, 0] * term[0] + K[r, 1] * term[1] + K[r, 2] * term[2]) / (j + 1)
            term[:] = nxt
            w += term
        w *= dt
    else:
        lam, Q = np.linalg.eigh(K)
        v = Q.T @ e0
        for r in range(3):
            v[r] *= _phi(max(lam[r], 0.0) / dt, dt)
        w = Q @ v
    for i in range(m):
        step = GYt[i, 0] * w[0] + GYt[i, 1] * w[1] + GYt[i, 2] * w[2]
        a[i] = min(max(a[i] - step, lo[i]), hi[i])


class ForceAdaptation:
    """Ŵ = [K̂p, K̂d] under (3.11c), integrated exactly per step, projected on its ranges."""

    def __init__(self, kp0: float, kd0: float, gamma: np.ndarray, kp_range: np.ndarray,
                 kd_range: np.ndarray) -> None:
        self.W = np.array([kp0, kd0], float)
        self.gamma = np.asarray(gamma, float)
        self.lo = np.array([kp_range[0], kd_range[0]], float)
        self.hi = np.array([kp_range[1], kd_range[1]], float)
        np.clip(self.W, self.lo, self.hi, out=self.W)

    def update(self, eta0: float, eta1: float, force: float, dt: float) -> None:
        """One step of dŴ/dt = −Γ₁ η (Ŵᵀη − F) with η = [eta0, eta1] frozen over dt."""
        force_flow(self.W, self.gamma, self.lo, self.hi, eta0, eta1, force, dt)

    @property
    def kp(self) -> float:
        return float(self.W[0])

    @property
    def kd(self) -> float:
        return float(self.W[1])


class LengthAdaptation:
    """â (the chapter's [D̂1, D̂3, D̂5, D̂7], or any robot's learnable parameters) under (3.11d),
    integrated exactly per step, projected on its range: ``length_range`` is one [lo, hi] pair
    for every parameter or a (2, len(a0)) array of per-parameter bounds."""

    def __init__(self, a0: np.ndarray, gamma: np.ndarray, length_range: np.ndarray) -> None:
        self.a = np.array(a0, float)
        self.gamma = np.asarray(gamma, float)
        rng = np.asarray(length_range, float)
        if rng.ndim == 1:
            rng = np.repeat(rng[:, None], len(self.a), axis=1)
        self.lo, self.hi = rng[0].copy(), rng[1].copy()
        if self.gamma.shape != self.a.shape or self.lo.shape != self.a.shape:
            raise ValueError(f"{len(self.a)} parameters need as many gains and bounds, got gains "
                             f"{self.gamma.shape} and bounds {rng.shape}")
        np.clip(self.a, self.lo, self.hi, out=self.a)

    def update(self, Y: np.ndarray, xdot: np.ndarray, dt: float) -> None:
        """One step of dâ/dt = −Γ₂ Yᵀ(Y â − ẋ) with Y (3×len(â)) and ẋ (3) frozen over dt."""
        length_flow(self.a, self.gamma, self.lo, self.hi, Y, xdot, dt)
