"""Exception types of forceqp.

Every error a user can cause (a bad scenario file, an unknown solver or setting, an
unwritable output folder) raises a subclass of :class:`ForceQPError`. The CLI maps all of
them to exit status 2 and prints ``str(error)`` as one line on stderr.
"""

from __future__ import annotations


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


class UnknownSolverError(ForceQPError, KeyError):
    """A backend name that the registry does not know (the message lists the valid ones)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class SettingError(ForceQPError, ValueError):
    """An unknown backend setting, profile, or a setting value of the wrong type."""


class SolverUnavailableError(ForceQPError, RuntimeError):
    """A backend whose Python package is not installed."""


class OutputError(ForceQPError, OSError):
    """An output folder or file that cannot be written."""
