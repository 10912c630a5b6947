"""forceqp: the per-step QP of robot force control as a pluggable part, and a benchmark of it.

    >>> import forceqp
    >>> trace = forceqp.simulate("circle", solver="osqp")     # swap the solver here
    >>> forceqp.solvers.available()
"""

from __future__ import annotations

from . import solvers
from .errors import (ForceQPError, OutputError, ScenarioError, SettingError,
                     SolverUnavailableError, UnknownSolverError)
from .loop import Controller, Simulation, simulate
from .scenario import Scenario, load_scenario, scenario_from_dict, shipped_scenarios
from .version import __version__

__all__ = [
    "__version__", "solvers", "simulate", "Simulation", "Controller", "Scenario", "load_scenario",
    "scenario_from_dict", "shipped_scenarios", "ForceQPError", "ScenarioError", "SettingError",
    "UnknownSolverError", "SolverUnavailableError", "OutputError",
]
