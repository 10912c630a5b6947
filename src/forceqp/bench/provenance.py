"""Where and with what a result was made: the machine, the packages, the commit (meta.json)."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping

from ..version import __version__

#: PyPI packages whose versions meta.json records (those installed).
META_PACKAGES: tuple[str, ...] = ("numpy", "pin", "qpsolvers", "osqp", "proxsuite", "clarabel", "daqp",
                                  "quadprog", "piqp", "pandas", "cvxpy")
#: The keys of meta.json, in order.
META_KEYS: tuple[str, ...] = ("forceqp", "git_commit", "python", "packages", "cpu", "cores", "command",
                              "started", "settings")


def git_commit() -> str | None:
    """HEAD of the git checkout forceqp is imported from, or None."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() or None


def cpu_model() -> str:
    """The CPU's model string (``/proc/cpuinfo``; else what :mod:`platform` knows)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def package_versions() -> dict[str, str]:
    """PyPI name → version of every installed package of :data:`META_PACKAGES`."""
    from importlib import metadata

    out = {}
    for pkg in META_PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def build_meta(command: str, started: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """meta.json content with exactly :data:`META_KEYS`."""

    return {
        "forceqp": __version__,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "packages": package_versions(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "command": command,
        "started": started,
        "settings": dict(settings),
    }


def now_iso() -> str:
    """The local time, ISO 8601 with its offset, to the second."""
    return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")
