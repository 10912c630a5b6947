"""Scenarios: the schema (:mod:`.schema`), the TOML parser (:mod:`.parse`, the one place that
knows key names and their errors) and the builder (:mod:`.build`, schema → robot model, plant,
controller; each model built once per run and handed to whoever needs it)."""

from __future__ import annotations

from .parse import load_scenario, scenario_from_dict, shipped_scenarios
from .schema import FaultSpec, PlantSpec, RobotSpec, Scenario, SurfaceSpec

__all__ = ["Scenario", "RobotSpec", "SurfaceSpec", "FaultSpec", "PlantSpec", "load_scenario",
           "scenario_from_dict", "shipped_scenarios"]
