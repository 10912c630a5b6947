"""Recursive least squares with exponential forgetting and a bounded covariance (``rls``).

Regression y = φᵀθ* (force: y = F, φ = η; kinematics: y = ẋ ∈ ℝ³, φᵀ = Y). With the forgetting
factor λ = e^{−dt/T} (T the memory time, ``forgetting_time``) and the prior covariance
P₀ = diag(p₀) (``rls_p0`` for [k, c]), the information matrix R = P⁻¹ follows

    R_k = λ R_{k−1} + (1 − λ) R₀ + φ_k φ_kᵀ,          R₀ = P₀⁻¹,  R_0 = R₀:

exponential forgetting whose forgotten information is replaced by the prior's, (1 − λ)R₀ per
step (Kulhavý & Zarrop, Int. J. Control 1993, "stabilised forgetting"). The estimates:

* force law (the prior's mean θ₀, the initial estimate, is part of what is mixed in):
      θ_k = θ_{k−1} + R_k⁻¹ [φ_k (y_k − φ_kᵀθ_{k−1}) + (1 − λ) R₀ (θ₀ − θ_{k−1})],
  i.e. R_kθ_k = λR_{k−1}θ_{k−1} + (1 − λ)R₀θ₀ + φ_k y_k: θ_k is the weighted ridge regression
  (R₀ + Σ_j λ^{k−j}φ_jφ_jᵀ)⁻¹(R₀θ₀ + Σ_j λ^{k−j}φ_j y_j). An entry the data do not excite
  (K̂d while ṡ ≈ 0) therefore returns to its prior over the memory time instead of random-
  walking with the noise;
* kinematic law (the arm's parameters are constant: no pull towards the prior, so what a
  motion taught is kept while the arm is at rest):
      θ_k = θ_{k−1} + R_k⁻¹ Y_kᵀ (ẋ_k − Y_k θ_{k−1});

each followed by the box projection.

Bounds on the covariance P_k = R_k⁻¹ (by induction on R_k), in the scaled coordinates
P̃ = D⁻¹PD⁻¹, D = √P₀, φ̃ = Dφ:

    I ⪰ P̃_k ⪰ I / (1 + max|φ̃|²/(1 − λ)).

So there is no wind-up: without excitation R_k → R₀ and P_k → P₀ from below, never above
(plain forgetting would grow P as λ^{−k}); and the gain does not vanish: under excitation P_k
stays above the lower bound, so the law keeps tracking. Without excitation (φ = 0) the
kinematic estimate does not move at all, and the force estimate only relaxes towards θ₀.

Stability (the standard RLS results, with the floor), for consistent data y = φᵀθ* and
θ̃ = θ − θ*:

* force law: R_kθ̃_k = λR_{k−1}θ̃_{k−1} + (1 − λ)R₀(θ₀ − θ*), and R_0θ̃_0 = R₀(θ₀ − θ*), so
  R_kθ̃_k = R₀θ̃_0 for every k: θ̃_k = P_kP₀⁻¹θ̃_0 ⪯ θ̃_0 in the R₀-norm, and
  V_k = θ̃_kᵀR_kθ̃_k = θ̃_0ᵀR₀P_kR₀θ̃_0 ≤ V_0, shrinking as information accumulates in each
  direction (θ̃ → 0 in the excited directions under persistent excitation);
* kinematic law: R_kθ̃_k = Mθ̃_{k−1}, M = λR_{k−1} + (1 − λ)R₀ ⪯ R_k, so
  V_k = θ̃_{k−1}ᵀMR_k⁻¹Mθ̃_{k−1} ≤ θ̃_{k−1}ᵀMθ̃_{k−1} ≤ V_{k−1} (R₀ ⪯ R_{k−1}), strictly when
  Y_k excites θ̃_{k−1}.

The box projection (a clip of each entry) keeps the estimates in their positive ranges; it is
the R-metric projection only when R is diagonal, so the results above are for the unprojected
update, and the clip is the safeguard.

Covariance reset (force law only): a prediction error |e| > max(RESET_MIN_N,
RESET_FRACTION·|F|) means the contact changed (a stiffness jump, a new surface) and the old
information is wrong: before the step R is set back to R₀ (P = P₀, the bound above) and the
prior's mean to the current estimate, so the new contact is identified in a few steps instead
of over the memory time. Lowering R to R₀ ⪯ R never increases V.

Numerics: the recursion is run in the scaled coordinates, where R̃₀ = I and R̃ ⪰ I: the m × m
solve is a Cholesky factorisation of a matrix with eigenvalues ≥ 1. Uses ``gains.p0`` (P₀, per
entry) and ``gains.memory_s`` (T).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .base import ForceLaw, LawGains, ParamLaw

#: Covariance reset of the force law: |e| above this fraction of |F| ...
RESET_FRACTION = 0.5
#: ... and above this absolute error (N).
RESET_MIN_N = 3.0


@njit(cache=True)
def _cholesky_solve(R, L, g):
    """g ← R⁻¹ g for a symmetric positive definite R (m × m), L an m × m workspace."""
    m = R.shape[0]
    for j in range(m):
        acc = R[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        d = math.sqrt(acc)
        L[j, j] = d
        for i in range(j + 1, m):
            acc = R[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / d
    for i in range(m):  # L z = g
        acc = g[i]
        for k in range(i):
            acc -= L[i, k] * g[k]
        g[i] = acc / L[i, i]
    for i in range(m - 1, -1, -1):  # Lᵀ x = z
        acc = g[i]
        for k in range(i + 1, m):
            acc -= L[k, i] * g[k]
        g[i] = acc / L[i, i]


@njit(cache=True)
def _forget(R, lam):
    """R̃ ← λR̃ + (1 − λ)I."""
    m = R.shape[0]
    for i in range(m):
        for j in range(m):
            R[i, j] *= lam
        R[i, i] += 1.0 - lam


@njit(cache=True)
def rls_force_step(W, W_prior, D, R, L, g, lo, hi, eta, force, lam, reset_fraction, reset_min):
    """One RLS step with stabilised forgetting for F = ηᵀW in scaled coordinates (module
    docstring); returns 1 on a covariance reset (R̃ ← I, prior ← Ŵ), else 0. D = √p₀, R the
    scaled information matrix, L, g workspaces."""
    m = W.shape[0]
    e = force
    for i in range(m):
        e -= eta[i] * W[i]
    reset = 0
    if abs(e) > reset_min and abs(e) > reset_fraction * abs(force):
        for i in range(m):
            for j in range(m):
                R[i, j] = 0.0
            R[i, i] = 1.0
            W_prior[i] = W[i]
        reset = 1
    _forget(R, lam)
    for i in range(m):
        phi = D[i] * eta[i]
        for j in range(m):
            R[i, j] += phi * D[j] * eta[j]
        # R̃⁻¹[φ̃ e + (1 − λ)(θ₀ − θ)/D]
        g[i] = phi * e + (1.0 - lam) * (W_prior[i] - W[i]) / D[i]
    _cholesky_solve(R, L, g)
    for i in range(m):
        W[i] = min(max(W[i] + D[i] * g[i], lo[i]), hi[i])
    return reset


@njit(cache=True)
def rls_param_step(a, D, R, L, g, e, lo, hi, Y, xdot, lam):
    """One RLS step for ẋ = Y a (3 outputs) in scaled coordinates; e (3) a workspace."""
    p = a.shape[0]
    for r in range(3):
        acc = xdot[r]
        for i in range(p):
            acc -= Y[r, i] * a[i]
        e[r] = acc
    _forget(R, lam)
    for i in range(p):
        for j in range(i, p):
            acc = 0.0
            for r in range(3):
                acc += Y[r, i] * Y[r, j]
            acc *= D[i] * D[j]
            R[i, j] += acc
            if j != i:
                R[j, i] += acc
        acc = 0.0
        for r in range(3):
            acc += Y[r, i] * e[r]
        g[i] = D[i] * acc
    _cholesky_solve(R, L, g)
    for i in range(p):
        a[i] = min(max(a[i] + D[i] * g[i], lo[i]), hi[i])


class _Rls:
    """Shared state: D = √P₀, the scaled information matrix R̃ (starts at I), workspaces."""

    def _init_rls(self, m: int) -> None:
        self.D = np.sqrt(self.p0)
        self.R = np.eye(m)
        self._L = np.zeros((m, m))
        self._g = np.zeros(m)
        self._dt = -1.0
        self._lam = 1.0

    def forgetting(self, dt: float) -> float:
        """λ = e^{−dt/T} (cached for a constant dt)."""
        if dt != self._dt:
            self._dt, self._lam = dt, math.exp(-dt / self.memory_s)
        return self._lam

    @property
    def covariance(self) -> np.ndarray:
        """P = D R̃⁻¹ D (allocates: for tests and analysis)."""
        return self.D[:, None] * np.linalg.inv(self.R) * self.D[None, :]


class RlsForce(_Rls, ForceLaw):
    """Ŵ by RLS with stabilised forgetting and covariance reset (module docstring)."""

    name = "rls"

    def __init__(self, theta0: np.ndarray, lo: np.ndarray, hi: np.ndarray, gains: LawGains) -> None:
        ForceLaw.__init__(self, theta0, lo, hi, gains)
        self._init_rls(self.theta.shape[0])
        self.prior = self.theta.copy()
        self.resets = 0

    def update(self, eta: np.ndarray, force: float, dt: float) -> None:
        self.resets += rls_force_step(self.theta, self.prior, self.D, self.R, self._L, self._g, self.lo,
                                      self.hi, eta, force, self.forgetting(dt), RESET_FRACTION,
                                      RESET_MIN_N)


class RlsParams(_Rls, ParamLaw):
    """p̂ by RLS with the covariance floor, no pull towards the prior (module docstring; no
    reset)."""

    name = "rls"

    def __init__(self, theta0: np.ndarray, lo: np.ndarray, hi: np.ndarray, gains: LawGains) -> None:
        ParamLaw.__init__(self, theta0, lo, hi, gains)
        self._init_rls(self.theta.shape[0])
        self._e = np.zeros(3)

    def update(self, Y: np.ndarray, xdot: np.ndarray, dt: float) -> None:
        rls_param_step(self.theta, self.D, self.R, self._L, self._g, self._e, self.lo, self.hi,
                       Y, xdot, self.forgetting(dt))
