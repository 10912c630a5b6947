"""The distributions a Monte Carlo sweep draws the unknowns from (:mod:`forceqp.bench.sweep`;
its reading, :mod:`forceqp.bench.robustness_report`, states them)."""

from __future__ import annotations

STIFFNESS_RANGE = (500.0, 50_000.0)   # N/m, log-uniform
DAMPING_RANGE = (5.0, 100.0)          # N s/m, uniform
LENGTH_DELTA = 0.03                   # m, ± around the scenario's true lengths (iiwa-dh)
PARAM_REL_DELTA = 0.08                # relative ± on a URDF arm's true parameters
THETA0_DELTA = 0.1                    # rad, ± per joint, clipped inside the limits
NOISE_RANGE = (0.0, 1.0)              # N, force-sensor noise σ
