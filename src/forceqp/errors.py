"""The one error tree of forceqp.

Every error a user can cause raises a subclass of :class:`ForceQPError`, where the fault is
found, naming the file and the key where there is one. The CLI maps all of them to exit
status 2 and prints ``str(error)`` as one line on stderr::

    ForceQPError
    ├── ScenarioError          a scenario file (or dict) is malformed: source, key, problem
    ├── RobotModelError        a robot description (URDF) cannot give a chain: key, problem
    ├── PlantError             a plant cannot be built from the model (e.g. MuJoCo)
    ├── SolverError
    │   ├── UnknownSolverError a backend name the registry does not know
    │   ├── SettingError       an unknown backend setting or profile, a value of a wrong type
    │   └── SolverUnavailableError  a backend whose package is not installed
    ├── UnknownNameError       an unknown name in another registry (law, objective, ...)
    ├── OutputError            an output folder or file that cannot be written
    ├── ReplayError            a run that cannot be replayed
    ├── DiffError              two results folders that cannot be compared (forceqp diff)
    └── MissingExtraError      a command needs an optional dependency (an extra) not installed
"""

from __future__ import annotations

from typing import Iterable


class ForceQPError(Exception):
    """Base class of every error forceqp raises on purpose."""


class ScenarioError(ForceQPError, ValueError):
    """A scenario file (or dict) is malformed.

    The message names the source (file path or ``<dict>``), the offending key in dotted
    form (``surface.normal``) and what is wrong.
    """

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        where = f"{source}: " if source else ""
        keypart = f"key '{key}': " if key else ""
        super().__init__(f"{where}{keypart}{problem}")


class RobotModelError(ForceQPError, ValueError):
    """A robot description that cannot give a chain; ``key`` is the scenario key it concerns
    (``urdf``, ``end_effector``, ...), ``problem`` what is wrong. The scenario parser adds the
    scenario file as a :class:`ScenarioError`."""

    def __init__(self, key: str, problem: str) -> None:
        self.key, self.problem = key, problem
        super().__init__(problem)


class PlantError(ForceQPError, ValueError):
    """A plant that cannot be built from the robot model (a joint type the physics engine
    cannot represent, a moving body without mass or inertia)."""


class SolverError(ForceQPError):
    """Base class of the backend registry's errors."""


class UnknownSolverError(SolverError, KeyError):
    """A backend name that the registry does not know (the message lists the valid ones)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class SettingError(SolverError, ValueError):
    """An unknown backend setting, profile, or a setting value of the wrong type."""


class SolverUnavailableError(SolverError, RuntimeError):
    """A backend whose Python package is not installed."""


class UnknownNameError(ForceQPError, ValueError):
    """A name that a registry (adaptation laws, objectives, ...) does not know; the message
    lists the valid ones."""

    def __init__(self, what: str, name: object, valid: Iterable[str]) -> None:
        self.what, self.name, self.valid = what, name, tuple(valid)
        super().__init__(f"unknown {what} {name!r}; available: {', '.join(self.valid)}")


class OutputError(ForceQPError, OSError):
    """An output folder or file that cannot be written."""


class ReplayError(ForceQPError, ValueError):
    """A run that cannot be replayed (missing trace, unknown scenario, robot without a model)."""


class DiffError(ForceQPError, ValueError):
    """Two results folders that cannot be compared: a missing folder or summary.csv, a file
    that is not a summary, duplicate cells, no cell in common, a malformed ``--fail-above``."""


class MissingExtraError(ForceQPError, ImportError):
    """A command needs an optional dependency that is not installed; the message names the
    extra that brings it (``pip install 'forceqp[replay]'``)."""

    def __init__(self, what: str, package: str, extra: str) -> None:
        self.what, self.package, self.extra = what, package, extra
        super().__init__(f"{what} needs the {package} package, which is not installed: "
                         f"pip install 'forceqp[{extra}]' (or pip install {package})")

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.what, self.package, self.extra))
