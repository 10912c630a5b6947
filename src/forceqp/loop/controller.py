"""The controller as the public API offers it: the control core's
:class:`~forceqp.control.controller.Controller` with a constructor from a scenario.

The core knows no scenario (the layer rule); this one name adds the builder's
:func:`~forceqp.scenario.build.controller` as ``Controller.from_scenario``, so a user's own
loop reads ``forceqp.Controller.from_scenario("circle", solver="reference")``.
"""

from __future__ import annotations

from typing import Any, Mapping

from ..control import controller as core
from ..control.problem import RELAXED_RHO
from ..robots.base import RobotModel
from ..scenario import Scenario, load_scenario
from ..scenario.build import controller as build_controller
from ..solvers.base import Backend


class Controller(core.Controller):
    """:class:`forceqp.control.controller.Controller`, with :meth:`from_scenario`."""

    @classmethod
    def from_scenario(cls, scenario: Scenario | str, solver: str | Backend = "reference",
                      profile: str = "default", settings: Mapping[str, Any] | None = None,
                      relaxed: bool = False, rho: float = RELAXED_RHO,
                      fallback: str | Any = "reference", robot: RobotModel | None = None,
                      ) -> "Controller":
        """The scenario's controller (its believed surface, initial estimates and gains), on
        ``robot`` (default: a new model of the scenario's arm)."""
        return build_controller(load_scenario(scenario), solver, profile, settings, relaxed, rho,
                                fallback, robot=robot, cls=cls)
