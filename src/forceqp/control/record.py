"""What the controller did in one control step: one small typed record.

:class:`~forceqp.control.controller.Controller` owns one :class:`StepRecord` and rewrites it
in place every step (``controller.record``); the loop's recorder
(:mod:`forceqp.loop.recorder`) reads it and nothing else of the controller. Array fields are
live views, valid until the next step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..solvers.base import Status


@dataclass(slots=True)
class StepRecord:
    """One step's outputs besides ω.

    Attributes:
        t: the step's time t_k = k dt (s).
        x_d: desired tool position x_d(t_k) (m, a view).
        orientation_error: ‖log(R_d Rᵀ)‖ (rad).
        force_d: desired force F_d(t_k) (N).
        kp_hat, kd_hat: K̂p (N/m), K̂d (N·s/m) after the step's adaptation.
        params_hat: p̂ after the step's adaptation (a view).
        eq_residual, box_violation: ‖Aω − b‖∞ and max box violation of the backend's answer.
        status: the backend's status.
        fell_back: 1 when the fallback's answer was applied.
        adapt_skipped: 1 when a non-finite reading skipped the adaptation.
        contact_state: 0 approach, 1 contact, 2 search, 3 landing (:mod:`forceqp.control.recovery`).
        n_hat: the normal estimate n̂ the step used (a view; :mod:`forceqp.control.surface`).
        solve_ns, setup_ns: the backend's solve and setup time (ns).
    """

    x_d: np.ndarray
    params_hat: np.ndarray
    n_hat: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    t: float = 0.0
    orientation_error: float = 0.0
    force_d: float = 0.0
    kp_hat: float = 0.0
    kd_hat: float = 0.0
    eq_residual: float = 0.0
    box_violation: float = 0.0
    status: Status = Status.OPTIMAL
    fell_back: int = 0
    adapt_skipped: int = 0
    contact_state: int = 0
    solve_ns: int = 0
    setup_ns: int = 0
