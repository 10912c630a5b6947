"""forceqp's per-step QPs (3.10) as a qpbenchmark test set.

Run (from the repository root, forceqp and qpbenchmark installed, no other argument)::

    qpbenchmark benchmarks/qpbenchmark/forceqp_steps.py --results-path results/qpbenchmark/forceqp_steps.csv run

Every problem is one control step of a shipped scenario's closed loop, recorded when the test
set is loaded (``forceqp.bench.export.record_problems``, ``reference`` in the loop, the scenario's
own dt):

    min_ω ½ ωᵀ P ω + qᵀ ω   s.t.   Ĵ(θ_k, â_k) ω = ẋ̂_r,k,   lb_k ≤ ω ≤ ub_k

with P = 2 I, q = 0 (so ½ ωᵀPω = ωᵀω), Ĵ the estimated Jacobian (m = 6 rows for "pose"
scenarios, 3 for "position"), ẋ̂_r the admittance reference (3.9) and the escape-velocity box.
Steps on which the box makes the equality unsatisfiable ("infeasible" steps: the reference
backend's least-squares stage certifies it) are kept: a solver is *correct* there when it
reports no solution (qpbenchmark's correct rate), and no solver can *succeed* on them.

Sample (deterministic, no random numbers):

1. Scenarios: every name in ``forceqp.shipped_scenarios()`` (sorted), so scenarios added to
   the package (other robots) join automatically; ``FORCEQP_QPB_SCENARIOS=a,b`` restricts it.
2. Each scenario's loop is recorded over its first ``min(duration, FORCEQP_QPB_SECONDS)``
   seconds (default 10 s: the first-contact transient, where the infeasible steps are, and
   a target switch at 5 s in ``fixed-points``).
3. A budget of ``FORCEQP_QPB_PROBLEMS`` problems (default 240) is split evenly over the
   scenarios (at least 2 each). Of a scenario's share s, ``ceil(s / 4)`` are infeasible steps
   (or all of them if there are fewer) and the rest optimal steps, each group taken at evenly
   spaced positions of its step list (``numpy.linspace`` over the indices, rounded, distinct).

Problem names: ``<scenario>_k<step, 6 digits>_<feasible|infeasible>``.

qpbenchmark's settings and tolerances are its own defaults (``default``, ``low_accuracy``,
``mid_accuracy``, ``high_accuracy``), so the results compare with its other test sets. The
report's author is ``FORCEQP_QPB_AUTHOR`` (default ``forceqp``): qpbenchmark 2.7.1 takes it
from ``run --author`` or else asks on the terminal (``input()`` in ``qpbenchmark.benchmark``);
this module answers that question in ``qpbenchmark.benchmark``'s namespace only, so an explicit
``--author`` still wins and no run ever waits for input.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Iterator

import numpy as np
import qpbenchmark
import qpbenchmark.benchmark
from qpbenchmark.problem import Problem

try:
    import forceqp
except ImportError:  # a clone that was not pip-installed: use its own sources
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src"))
    import forceqp

from forceqp.bench.export import record_problems
from forceqp.scenario import load_scenario

DEFAULT_PROBLEMS = 240
DEFAULT_SECONDS = 10.0
DEFAULT_AUTHOR = "forceqp"


def _answer_author(prompt: str = "") -> str:
    """What qpbenchmark's author question gets (module docstring)."""
    return os.environ.get("FORCEQP_QPB_AUTHOR", DEFAULT_AUTHOR)


qpbenchmark.benchmark.input = _answer_author


def _env_number(name: str, default: float, kind: type) -> float:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    try:
        value = kind(raw)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise SystemExit(f"forceqp_steps: {name}={raw!r} is not {what}") from None
    if not value > 0:
        raise SystemExit(f"forceqp_steps: {name} must be > 0, got {raw!r}")
    return value


def spaced(indices: np.ndarray, count: int) -> np.ndarray:
    """``count`` entries of ``indices`` at evenly spaced positions (all of them if fewer)."""
    if count >= len(indices):
        return indices
    if count <= 0:
        return indices[:0]
    pos = np.unique(np.round(np.linspace(0, len(indices) - 1, count)).astype(int))
    return indices[pos]


def sample_steps(status: np.ndarray, share: int) -> tuple[np.ndarray, np.ndarray]:
    """Rule 3 of the module docstring: (feasible steps, infeasible steps) for one scenario."""
    infeasible = np.flatnonzero(status == "infeasible")
    feasible = np.flatnonzero(status == "optimal")
    bad = spaced(infeasible, math.ceil(share / 4))
    good = spaced(feasible, share - len(bad))
    return good, bad


def scenario_names() -> list[str]:
    """Rule 1 of the module docstring."""
    names = sorted(forceqp.shipped_scenarios())
    only = os.environ.get("FORCEQP_QPB_SCENARIOS", "").strip()
    if only:
        wanted = [s.strip() for s in only.split(",") if s.strip()]
        unknown = [s for s in wanted if s not in names]
        if unknown:
            raise SystemExit(f"forceqp_steps: unknown scenario(s) {unknown}; shipped: {names}")
        names = wanted
    return names


class ForceqpSteps(qpbenchmark.TestSet):
    """The sampled per-step problems of forceqp's shipped scenarios (module docstring)."""

    @property
    def description(self) -> str:
        return (
            "Per-step QPs of forceqp's closed loop (adaptive admittance force control, "
            "eq. 3.10): min ||w||^2 s.t. J w = xdot_r, lb <= w <= ub, n joint velocities "
            "(7 on the iiwa and the Panda, 6 on the UR5e), m = 6 or 3 equality rows, dense, recorded with forceqp's reference solver in the "
            f"loop. Scenarios: {', '.join(self.scenarios)}. {self.sample_note}"
        )

    @property
    def title(self) -> str:
        return "forceqp per-step QPs (force control, eq. 3.10)"

    @property
    def sparse_only(self) -> bool:
        return False

    def __init__(self) -> None:
        budget = int(_env_number("FORCEQP_QPB_PROBLEMS", DEFAULT_PROBLEMS, int))
        seconds = float(_env_number("FORCEQP_QPB_SECONDS", DEFAULT_SECONDS, float))
        self.scenarios = scenario_names()
        share = max(2, budget // len(self.scenarios))
        self.problems: list[Problem] = []
        counts = []
        for name in self.scenarios:
            sc = load_scenario(name)
            data = record_problems(sc, duration=min(sc.duration, seconds))
            good, bad = sample_steps(data["status"], share)
            for k in sorted(np.concatenate([good, bad])):
                kind = "infeasible" if data["status"][k] == "infeasible" else "feasible"
                self.problems.append(Problem(
                    data["P"][k].copy(), data["q"][k].copy(), None, None,
                    data["A"][k].copy(), data["b"][k].copy(),
                    data["lb"][k].copy(), data["ub"][k].copy(),
                    name=f"{name}_k{int(k):06d}_{kind}",
                ))
            counts.append(f"{name}: {len(good)} feasible + {len(bad)} infeasible of "
                          f"{len(data['status'])} steps")
        self.sample_note = (f"Sample: {budget} problems budget, first {seconds:g} s of each "
                            f"scenario; " + "; ".join(counts) + ".")
        super().__init__()

    def __iter__(self) -> Iterator[Problem]:
        yield from self.problems
