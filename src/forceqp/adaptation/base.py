"""The adaptation-law interface: one estimate, one ``update`` per control step, a box projection.

Two kinds of estimate, each a linear regression y = φᵀθ* with a measured regressor:

* the interaction parameters Ŵ (:class:`ForceLaw`): the contact model F = k s + c ṡ (3.4), with
  θ = [k, c] and η = [s, ṡ]; with surface-offset estimation F = k (s_nom + δ) + c ṡ
  = k s_nom + c ṡ + (kδ)·1 is linear in θ = [k, c, kδ] with η = [s_nom, ṡ, 1]
  (:mod:`forceqp.control.controller`). The measurement is the force reading F (N).
* the kinematic parameters p̂ (:class:`ParamLaw`): ẋ = J_pos(θ, p) ω = Y(θ, ω) p (3.3), with
  the 3 × n_params regressor Y and the measured task velocity ẋ (m/s).

A law is given the regressor and the measurement of one step, frozen over the step's dt, moves
its estimate, then projects it onto the box [lo, hi] (the documented positive ranges: K̂p and
K̂d never reach 0). Every law is built once per run and allocates nothing per step.

:class:`LawGains` carries what the laws may use, from the scenario's ``[controller]``: the
gradient gains Γ, the initial covariance P₀ and the memory time T (s).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np


@dataclass(frozen=True)
class LawGains:
    """The tuning a law may read (each law documents which part it uses).

    Attributes:
        gamma: gradient gains Γ (diagonal, one per parameter).
        p0: initial (and maximal) covariance P₀ (diagonal, one per parameter), for ``rls``.
        memory_s: memory time T (s): the forgetting factor λ = e^{−dt/T} of ``rls``, the
            normalisation time of ``normalized``.
    """

    gamma: np.ndarray
    p0: np.ndarray
    memory_s: float


class _Estimate:
    """An estimate θ̂ kept inside a box [lo, hi] (lo ≤ hi, finite)."""

    name: ClassVar[str] = ""

    def __init__(self, theta0: np.ndarray, lo: np.ndarray, hi: np.ndarray, gains: LawGains) -> None:
        self.lo = np.array(lo, float)
        self.hi = np.array(hi, float)
        self.theta = np.array(theta0, float)
        m = self.theta.shape[0]
        if self.lo.shape != (m,) or self.hi.shape != (m,) or np.any(self.lo > self.hi):
            raise ValueError(f"box [lo, hi] must have {m} entries with lo <= hi")
        gamma, p0 = np.asarray(gains.gamma, float), np.asarray(gains.p0, float)
        if gamma.shape != (m,) or p0.shape != (m,):
            raise ValueError(f"gamma and p0 must have {m} entries, got {gamma.shape}, {p0.shape}")
        if not (np.all(gamma > 0) and np.all(p0 > 0) and gains.memory_s > 0):
            raise ValueError("gamma, p0 and memory_s must be > 0")
        self.gamma = gamma.copy()
        self.p0 = p0.copy()
        self.memory_s = float(gains.memory_s)
        np.clip(self.theta, self.lo, self.hi, out=self.theta)


class ForceLaw(_Estimate, ABC):
    """Ŵ = θ̂ for the force regression F = ηᵀθ (θ = [k, c] or [k, c, kδ])."""

    @property
    def W(self) -> np.ndarray:
        """The estimate (a live view)."""
        return self.theta

    @abstractmethod
    def update(self, eta: np.ndarray, force: float, dt: float) -> None:
        """One step with the regressor η (frozen over dt) and the force reading F (finite)."""


class ParamLaw(_Estimate, ABC):
    """p̂ = θ̂ for the velocity regression ẋ = Y(θ, ω) p (3.3)."""

    @property
    def a(self) -> np.ndarray:
        """The estimate (a live view)."""
        return self.theta

    @abstractmethod
    def update(self, Y: np.ndarray, xdot: np.ndarray, dt: float) -> None:
        """One step with the regressor Y (3 × n_params, frozen over dt) and the measured ẋ."""


@dataclass(frozen=True)
class Law:
    """A registered adaptation law: its name, a one-line description, its two estimators, and
    how the controller treats its estimates (the law carries its behaviour; nothing outside
    the registry compares law names).

    Attributes:
        printed_admittance: the reference (3.9) divides by K̂d as printed. False: by
            max(K̂d, dt·K̂p), which keeps the sampled admittance from overshooting
            (:mod:`forceqp.control.controller`, step 2).
        recovers_contact: the controller searches for a lost contact by default (a scenario's
            ``contact_recovery`` overrides it).
    """

    name: str
    description: str
    force: type[ForceLaw]
    params: type[ParamLaw]
    printed_admittance: bool = False
    recovers_contact: bool = True
