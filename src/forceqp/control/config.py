"""The controller's typed configuration: gains, adaptation law, rates and ranges.

The control core's own value (a scenario's ``[controller]`` table parses into it, but it knows
nothing of TOML): :class:`~forceqp.control.controller.Controller` reads it, nothing else does.
Units: alpha (1/s, the escape-velocity gain α of §3.3.1), epsilon (s, the network's time
constant ε of (3.11a-b)), gamma_w, gamma_a (the adaptation gains Γ₁, Γ₂ of (3.11c, d)),
tangential_gain, orientation_gain (1/s, K_t, K_o of (3.9)), stiffness_range (N/m),
damping_range (N·s/m), length_range (m), forgetting_time (s), contact_timeout (s),
search_speed (m/s); contact (:mod:`forceqp.control.recovery`, :mod:`forceqp.control.surface`):
approach_speed (m/s, None: the chapter's unguarded approach), force_ramp_time (s),
normal_estimation ("model" or "force"), normal_filter_time (s).

The step QP's objective (:mod:`forceqp.control.objectives`): ``objective`` (a registered name,
default the chapter's "velocity"), ``objective_gain`` κ (1/s for "repetitive"),
``joint_weights`` (one per joint, "weighted"); the acceleration-level bounds
(:mod:`forceqp.control.bounds`): ``acceleration_bounds`` "none", "box" or "viable" (the limits ā
are the robot's, ``[robot] acceleration_limits``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ControllerConfig:
    alpha: float = 8.0
    epsilon: float = 0.002
    gamma_w: np.ndarray = field(default_factory=lambda: np.array([5000.0, 3000.0]))
    gamma_a: np.ndarray = field(default_factory=lambda: np.full(4, 100.0))
    adapt: bool = True
    eta: str = "measured"
    tangential_gain: float = 10.0
    orientation_gain: float = 10.0
    stiffness_range: np.ndarray = field(default_factory=lambda: np.array([100.0, 1.0e6]))
    damping_range: np.ndarray = field(default_factory=lambda: np.array([0.5, 1.0e4]))
    length_range: np.ndarray = field(default_factory=lambda: np.array([0.05, 1.0]))
    adaptation: str = "chapter"
    forgetting_time: float = 0.5
    rls_p0: np.ndarray = field(default_factory=lambda: np.array([1.0e9, 1.0e4]))
    estimate_surface_offset: bool = False
    contact_timeout: float = 0.2
    search_speed: float = 0.05
    #: search for a lost contact (None: the law's default, ``Law.recovers_contact``)
    contact_recovery: bool | None = None
    objective: str = "velocity"
    objective_gain: float = 1.0
    joint_weights: np.ndarray | None = None
    acceleration_bounds: str = "none"
    # -- contact: guarded approach and landing, normal estimation --------------------------
    #: |ṡ_r| limit in approach and landing (m/s); None: the chapter's (3.9) unchanged
    approach_speed: float | None = None
    #: the landing's force-reference ramp F₀ → F_d (s)
    force_ramp_time: float = 0.2
    #: n̂ from the believed surface ("model") or from the measured force vector ("force")
    normal_estimation: str = "model"
    #: time constant of the force-based normal estimate (s)
    normal_filter_time: float = 0.02
