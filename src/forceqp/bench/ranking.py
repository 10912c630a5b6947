"""The ranking up front: which backend for which kind of problem, at what accuracy and cost.

Computed from a bench folder's rows (summary.csv), per *family* of scenarios (:data:`FAMILIES`, the first rule a row meets) and
backend (the ``solver`` column; all laws and profiles of a family pooled):

- ``within``: cells meeting the success criteria (:data:`forceqp.bench.criteria.CRITERIA`:
  steady-state force and tangential RMSE below their thresholds, every bound kept; a run that
  diverged fails them), of ``cells``;
- ``accuracy``: the median over the cells of ``sol_err_median`` (‖ω − ω*‖∞ against
  ``reference`` on the very problem the backend saw, rad/s);
- ``solve_us_median``, ``solve_us_p99``: the medians over the cells of those columns;
- ``fallbacks``: ``fallback_steps`` summed over the cells.

Backends are sorted by ``within`` (share, descending), then ``accuracy`` (ascending; the
accuracy of values within 1e-12 of each other counts as equal), then ``solve_us_median``;
each row's reason names the first of these keys that sets it apart from the next backend
down, with both numbers. No sentence is fixed: every word about a result comes from the rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from .criteria import CRITERIA, Criteria

#: A family: its name and the rule a summary row meets to belong to it (first match wins).
FAMILIES: tuple[tuple[str, Callable[[Mapping[str, Any]], bool]], ...] = (
    ("objectives", lambda r: str(r.get("objective", "velocity") or "velocity") not in ("velocity", "nan")),
    ("contact", lambda r: str(r.get("surface_shape", "plane") or "plane") not in ("plane", "nan")
     or _finite(r.get("approach_speed_m_s"))),
    ("physics", lambda r: str(r.get("plant", "kinematic")) == "mujoco"),
    ("robots", lambda r: str(r.get("robot", "iiwa-dh")) != "iiwa-dh"),
    ("chapter", lambda r: True),
)
#: Accuracy values this close count as equal when ranking.
ACCURACY_TIE = 1e-12


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def family(row: Mapping[str, Any]) -> str:
    """The family of a summary row (:data:`FAMILIES`)."""
    for name, rule in FAMILIES:
        if rule(row):
            return name
    return "chapter"  # pragma: no cover - the last rule matches every row


@dataclass(frozen=True)
class Standing:
    """One backend in one family."""

    family: str
    solver: str
    cells: int
    within: int
    accuracy: float
    solve_us_median: float
    solve_us_p99: float
    fallbacks: int

    @property
    def share(self) -> float:
        return self.within / self.cells if self.cells else 0.0


def _median(values: Iterable[float]) -> float:
    v = np.array([x for x in values if math.isfinite(x)], float)
    return float(np.median(v)) if v.size else math.nan


def standings(rows: Iterable[Mapping[str, Any]], criteria: Criteria = CRITERIA) -> dict[str, list[Standing]]:
    """Family → its backends' standings, ranked (module docstring)."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((family(r), str(r["solver"])), []).append(r)
    out: dict[str, list[Standing]] = {}
    for (fam, solver), rs in groups.items():
        out.setdefault(fam, []).append(Standing(
            family=fam, solver=solver, cells=len(rs), within=sum(criteria.success(r) for r in rs),
            accuracy=_median(_num(r.get("sol_err_median")) for r in rs),
            solve_us_median=_median(_num(r.get("solve_us_median")) for r in rs),
            solve_us_p99=_median(_num(r.get("solve_us_p99")) for r in rs),
            fallbacks=int(sum(_num(r.get("fallback_steps")) for r in rs if _finite(r.get("fallback_steps")))),
        ))
    order = [name for name, _ in FAMILIES]
    return {fam: sorted(out[fam], key=_key) for fam in sorted(out, key=order.index)}


def _key(s: Standing) -> tuple[float, float, float]:
    acc = s.accuracy if math.isfinite(s.accuracy) else math.inf
    return (-s.share, math.floor(acc / ACCURACY_TIE) if math.isfinite(acc) else math.inf,
            s.solve_us_median if math.isfinite(s.solve_us_median) else math.inf)


def _g(v: float) -> str:
    return f"{v:.3g}" if math.isfinite(v) else "nan"


def reason(s: Standing, below: Standing | None) -> str:
    """Why ``s`` ranks above ``below`` (the first key that differs), or how it stands if last."""
    if below is None:
        return "last of its family"
    if s.share != below.share:
        return (f"more cells within the criteria ({s.within}/{s.cells}) than `{below.solver}` "
                f"({below.within}/{below.cells})")
    ka, kb = _key(s)[1], _key(below)[1]
    if ka != kb:
        return (f"as many cells within the criteria as `{below.solver}`, more accurate "
                f"(median ‖ω − ω*‖∞ {_g(s.accuracy)} against {_g(below.accuracy)} rad/s)")
    return (f"as many cells within the criteria and as accurate as `{below.solver}`, faster "
            f"(solve median {_g(s.solve_us_median)} µs against {_g(below.solve_us_median)} µs)")


def ranking_lines(rows: Iterable[Mapping[str, Any]], criteria: Criteria = CRITERIA) -> list[str]:
    """The Markdown section: one table per family, ranked, each row with its computed reason."""
    table = standings(list(rows), criteria)
    if not table:
        return ["(no finished cells)"]
    lines = []
    for fam, ss in table.items():
        lines += [f"### {fam} scenarios", "",
                  "| rank | backend | cells within criteria | median ‖ω − ω*‖∞ (rad/s) | solve µs median | "
                  "solve µs p99 | fallback steps | why here |",
                  "|---|---|---|---|---|---|---|---|"]
        for i, s in enumerate(ss):
            below = ss[i + 1] if i + 1 < len(ss) else None
            lines.append(f"| {i + 1} | `{s.solver}` | {s.within}/{s.cells} | {_g(s.accuracy)} | "
                         f"{_g(s.solve_us_median)} | {_g(s.solve_us_p99)} | {s.fallbacks} | {reason(s, below)} |")
        lines.append("")
    return lines
