"""Where and with what a result was made: the machine, the packages, the commit (meta.json)."""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping

from ..version import __version__

#: PyPI packages whose versions meta.json records (those installed).
META_PACKAGES: tuple[str, ...] = ("numpy", "pin", "qpsolvers", "osqp", "proxsuite", "clarabel", "daqp",
                                  "quadprog", "piqp", "pandas", "cvxpy")
#: The keys of meta.json, in order.
META_KEYS: tuple[str, ...] = ("forceqp", "git_commit", "python", "packages", "cpu", "cores", "command",
                              "started", "settings", "throughput")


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


def build_meta(command: str, started: str, settings: Mapping[str, Any],
               throughput: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """meta.json content with exactly :data:`META_KEYS` (``throughput``: closed-loop steps per
    second per worker, :func:`throughput`; None where nothing ran a loop)."""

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
        "throughput": None if throughput is None else dict(throughput),
    }


def throughput(runs: Iterable[tuple[str, str, int, float]]) -> dict[str, Any] | None:
    """Closed-loop steps per second per worker from (plant, backend, steps, loop seconds) of
    each run — the loop's own time (Σ ``period_us``: sense, control, record and the plant's
    step), so the figure does not depend on how many workers ran side by side: ``all`` over
    every run and ``by_plant_backend`` per ``plant/backend``."""
    total_steps, total_s = 0, 0.0
    groups: dict[str, list[float]] = {}
    for plant, backend, steps, seconds in runs:
        if steps > 0 and seconds > 0 and math.isfinite(seconds):
            total_steps += steps
            total_s += seconds
            g = groups.setdefault(f"{plant}/{backend}", [0.0, 0.0])
            g[0] += steps
            g[1] += seconds
    if not total_steps:
        return None
    return {"all": total_steps / total_s,
            "by_plant_backend": {k: v[0] / v[1] for k, v in sorted(groups.items())}}


def now_iso() -> str:
    """The local time, ISO 8601 with its offset, to the second."""
    return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")
