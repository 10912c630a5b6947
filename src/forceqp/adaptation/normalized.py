"""The normalised gradient law (``normalized``): the chapter's gradient divided by 1 + T ηᵀΓη.

For the force regression F = ηᵀW (Ioannou & Sun, *Robust Adaptive Control*, §4.3, the
normalised gradient with m² = 1 + α n_s², here n_s² = ηᵀΓη and α = T, the memory time):

    dŴ/dt = −Γ η e / m²,     e = ηᵀŴ − F,     m² = 1 + T ηᵀΓη.

Along the excited direction the prediction error decays at the rate c/(1 + T c), c = ηᵀΓη:
like the chapter's law (rate c) while c ≪ 1/T, and at the rate 1/T, whatever the scale of η,
once c ≫ 1/T (a large Γ). Large regressor values (an impact's ṡ) therefore cannot make the
update large: |dŴ/dt| ≤ |Γη| |e|/(1 + T c) stays bounded by the error.

Stability (Lyapunov): V = ½ W̃ᵀΓ⁻¹W̃, dV/dt = −(W̃ᵀη)²/m² ≤ 0 when F = Wᵀη; moreover
e/m ∈ L₂ ∩ L∞ and dŴ/dt ∈ L₂ whatever η does (the normalised law's standard result). The box
projection is the Γ⁻¹-metric projection (Γ diagonal) and never increases V.

The kinematic parameters (3.3), the same normalisation with n_s² = tr(YΓYᵀ):

    dâ/dt = −Γ Yᵀ(Yâ − ẋ) / (1 + T tr(YΓYᵀ)),     V = ½ ãᵀΓ⁻¹ã,  dV/dt = −|Yã|²/m² ≤ 0.

Integration: m² is frozen with η (resp. Y) over the step, so each step is the exact flow of a
linear ODE, the chapter's kernels with Γ/m² (:mod:`forceqp.adaptation.chapter`): unconditionally
stable, never overshooting the least-squares fit. Uses ``gains.gamma`` (Γ) and
``gains.memory_s`` (T).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .base import ForceLaw, LawGains, ParamLaw
from .chapter import gradient_flow, length_flow


@njit(cache=True)
def normalized_force_flow(W, gamma, lo, hi, eta, force, dt, T):
    """Ŵ ← exact flow of dŴ/dt = −Γη(Ŵᵀη − F)/(1 + T ηᵀΓη) over dt, then projection."""
    c = 0.0
    for i in range(W.shape[0]):
        c += gamma[i] * eta[i] * eta[i]
    gradient_flow(W, gamma, lo, hi, eta, force, dt, 1.0 / (1.0 + T * c))


@njit(cache=True)
def normalized_param_flow(a, gamma, scaled, lo, hi, Y, xdot, dt, T):
    """â ← exact flow of dâ/dt = −ΓYᵀ(Yâ − ẋ)/(1 + T tr(YΓYᵀ)) over dt, then projection
    (``scaled`` is a workspace of a's size, receiving Γ/m²)."""
    tr = 0.0
    for i in range(a.shape[0]):
        col = Y[0, i] * Y[0, i] + Y[1, i] * Y[1, i] + Y[2, i] * Y[2, i]
        tr += gamma[i] * col
    inv_m2 = 1.0 / (1.0 + T * tr)
    for i in range(a.shape[0]):
        scaled[i] = gamma[i] * inv_m2
    length_flow(a, scaled, lo, hi, Y, xdot, dt)


class NormalizedForce(ForceLaw):
    """Ŵ under the normalised gradient (module docstring)."""

    name = "normalized"

    def update(self, eta: np.ndarray, force: float, dt: float) -> None:
        normalized_force_flow(self.theta, self.gamma, self.lo, self.hi, eta, force, dt,
                              self.memory_s)


class NormalizedParams(ParamLaw):
    """p̂ under the normalised gradient (module docstring)."""

    name = "normalized"

    def __init__(self, theta0: np.ndarray, lo: np.ndarray, hi: np.ndarray, gains: LawGains) -> None:
        super().__init__(theta0, lo, hi, gains)
        self._scaled = np.zeros_like(self.theta)

    def update(self, Y: np.ndarray, xdot: np.ndarray, dt: float) -> None:
        normalized_param_flow(self.theta, self.gamma, self._scaled, self.lo, self.hi, Y, xdot, dt,
                              self.memory_s)
