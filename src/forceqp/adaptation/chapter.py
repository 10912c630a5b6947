"""The chapter's adaptation laws (3.11c) and (3.11d) (law ``chapter``, the default).

Interaction parameters Ŵ = [K̂p, K̂d] (3.11c, sign and η as decided in NOTES.md). The law is
the gradient of the force prediction error:

    dŴ/dt = −Γ₁ η (Ŵᵀη − F),

with the measured regressor η = [s, ṡ] (``eta="measured"``, default) so that F = Wᵀη holds
in contact and V₁ = ½ W̃ᵀΓ₁⁻¹W̃ obeys dV₁/dt = −(W̃ᵀη)² ≤ 0. With the chapter's printed
η = [s, ṡ_r] (``eta="printed"``, ṡ_r the commanded normal rate) Ŵᵀη = F_d by construction and
the same formula is the printed dŴ/dt = −Γ₁ η (F_d − F). Out of contact there is no force
information: the law is gated to steps with F > 0 and s > 0 (NOTES.md).

Stability (Lyapunov): V₁ = ½ W̃ᵀΓ₁⁻¹W̃ and V₂ = ½ ãᵀΓ₂⁻¹ã are non-increasing along the flows
(W̃ = Ŵ − W, ã = â − a); the projection onto a box is the Γ⁻¹-metric projection (Γ diagonal),
which never increases them either, since the true parameters lie in the box. Convergence of
the estimate (not only of the prediction error) needs persistent excitation of η (resp. Y).

With surface-offset estimation Ŵ = [K̂p, K̂d, (kδ)^] and η = [s_nom, ṡ, 1]: the same gradient
flow on three entries (:func:`gradient_flow`, with Γ of the third entry set by the caller).

Kinematic parameters â (3.11d), the gradient of the velocity prediction error (position rows):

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

from .base import ForceLaw, LawGains, ParamLaw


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
    """â ← exact flow of dâ/dt = −Γ₂Yᵀ(Yâ − ẋ) over dt (Y 3 × p, ẋ frozen), then projection.

    â⁺ = â − Γ₂Yᵀ · dt φ₁(−K dt) e₀ with K = YΓ₂Yᵀ, e₀ = Yâ − ẋ, φ₁(z) = (e^z − 1)/z. For
    ‖K dt‖ < 1/2 (the usual case at 1 kHz) φ₁ is summed as its Taylor series on the vector
    e₀ (16 terms: truncation < 1e-17 relative); otherwise through the eigen-decomposition.
    """
    p = a.shape[0]
    GYt = np.empty((p, 3))
    for i in range(p):
        for r in range(3):
            GYt[i, r] = gamma[i] * Y[r, i]
    e0 = np.empty(3)
    for r in range(3):
        acc = -xdot[r]
        for i in range(p):
            acc += Y[r, i] * a[i]
        e0[r] = acc
    K = np.empty((3, 3))
    norm2 = 0.0
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for i in range(p):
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
    for i in range(p):
        step = GYt[i, 0] * w[0] + GYt[i, 1] * w[1] + GYt[i, 2] * w[2]
        a[i] = min(max(a[i] - step, lo[i]), hi[i])


@njit(cache=True)
def gradient_flow(W: np.ndarray, gamma: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  eta: np.ndarray, force: float, dt: float, scale: float) -> None:
    """Ŵ ← exact flow of dŴ/dt = −σΓη(Ŵᵀη − F) over dt (η, F frozen; σ = ``scale``), then the
    projection. The prediction error decays as e₀e^{−σc t}, c = ηᵀΓη, so
    Ŵ⁺ = Ŵ − σΓη e₀ φ(σc, dt), φ(c, dt) = (1 − e^{−c dt})/c. Any number of entries."""
    m = W.shape[0]
    e0 = -force
    c = 0.0
    for i in range(m):
        e0 += W[i] * eta[i]
        c += gamma[i] * eta[i] * eta[i]
    k = scale * e0 * _phi(scale * c, dt)
    for i in range(m):
        W[i] = min(max(W[i] - gamma[i] * eta[i] * k, lo[i]), hi[i])


class ChapterForce(ForceLaw):
    """Ŵ under (3.11c): dŴ/dt = −Γ₁η(Ŵᵀη − F), exact flow per step, box projection.

    Uses ``gains.gamma`` (Γ₁). Lyapunov function V₁ = ½W̃ᵀΓ₁⁻¹W̃, dV₁/dt = −(W̃ᵀη)² ≤ 0 when
    F = Wᵀη (module docstring). Two entries run the chapter's own kernel (:func:`force_flow`).
    """

    name = "chapter"

    def update(self, eta: np.ndarray, force: float, dt: float) -> None:
        if self.theta.shape[0] == 2:
            force_flow(self.theta, self.gamma, self.lo, self.hi, eta[0], eta[1], force, dt)
        else:
            gradient_flow(self.theta, self.gamma, self.lo, self.hi, eta, force, dt, 1.0)


class ChapterParams(ParamLaw):
    """p̂ under (3.11d): dâ/dt = −Γ₂Yᵀ(Yâ − ẋ), exact flow per step, box projection.

    Uses ``gains.gamma`` (Γ₂). Lyapunov function V₂ = ½ãᵀΓ₂⁻¹ã, dV₂/dt = −|Yã|² ≤ 0.
    """

    name = "chapter"

    def update(self, Y: np.ndarray, xdot: np.ndarray, dt: float) -> None:
        length_flow(self.theta, self.gamma, self.lo, self.hi, Y, xdot, dt)


# -- the former API (forceqp.adaptation.ForceAdaptation / LengthAdaptation), kept -------------


class ForceAdaptation(ChapterForce):
    """Ŵ = [K̂p, K̂d] under (3.11c) (the former constructor: scalars and two ranges)."""

    def __init__(self, kp0: float, kd0: float, gamma: np.ndarray, kp_range: np.ndarray,
                 kd_range: np.ndarray) -> None:
        gamma = np.asarray(gamma, float)
        super().__init__(np.array([kp0, kd0], float), np.array([kp_range[0], kd_range[0]], float),
                         np.array([kp_range[1], kd_range[1]], float),
                         LawGains(gamma, np.ones(2), 1.0))

    def update(self, eta0: float, eta1: float, force: float, dt: float) -> None:  # type: ignore[override]
        """One step of dŴ/dt = −Γ₁ η (Ŵᵀη − F) with η = [eta0, eta1] frozen over dt."""
        force_flow(self.theta, self.gamma, self.lo, self.hi, eta0, eta1, force, dt)

    @property
    def kp(self) -> float:
        return float(self.theta[0])

    @property
    def kd(self) -> float:
        return float(self.theta[1])


class LengthAdaptation(ChapterParams):
    """â under (3.11d) (the former constructor): ``length_range`` is one [lo, hi] pair for every
    entry or a (2, p) array of per-parameter bounds."""

    def __init__(self, a0: np.ndarray, gamma: np.ndarray, length_range: np.ndarray) -> None:
        a0 = np.array(a0, float)
        p = a0.shape[0]
        rng = np.asarray(length_range, float)
        if rng.ndim == 1:
            rng = np.repeat(rng[:, None], p, axis=1)
        if rng.shape != (2, p):
            raise ValueError(f"{p} parameters need [lo, hi] or (2, {p}) bounds, got {rng.shape}")
        super().__init__(a0, rng[0].copy(), rng[1].copy(),
                         LawGains(np.broadcast_to(np.asarray(gamma, float), (p,)).copy(),
                                  np.ones(p), 1.0))
