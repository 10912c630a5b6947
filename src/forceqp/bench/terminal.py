"""The compact result table `forceqp bench` prints at its end (scenario × backend).

Columns: tangential position RMSE after the settle time (mm), force RMSE after the settle time
(N), steps with a bound broken beyond the criteria's tolerance, solve time median and p99 (µs),
steps where the fallback was applied. Values come from the summary rows as written. When the
rows ran more than one adaptation law (``--laws``), the backend shows its law in brackets.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

#: (header, summary column, format)
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("pos RMSE mm", "pos_rmse_m", "mm"),
    ("force RMSE N", "force_rmse_n", ".3g"),
    ("violations", "violation_steps", "d"),
    ("solve µs med", "solve_us_median", ".3g"),
    ("solve µs p99", "solve_us_p99", ".3g"),
    ("fallbacks", "fallback_steps", "d"),
)


def _cell(value: Any, fmt: str) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "—"
    if not math.isfinite(v):
        return "—" if math.isnan(v) else str(v)
    if fmt == "mm":
        return f"{v * 1e3:.3g}"
    if fmt == "d":
        return str(int(v))
    return format(v, fmt)


def result_table(rows: Iterable[Mapping[str, Any]]) -> str:
    """A fixed-width text table of the summary rows, one line per (scenario, solver, profile)."""
    rows = list(rows)
    head = ["scenario", "backend"] + [h for h, _, _ in COLUMNS]
    body = []
    several_laws = len({str(r.get("adaptation", "")) for r in rows}) > 1
    for r in rows:
        backend = str(r.get("solver", ""))
        if str(r.get("profile", "default")) != "default":
            backend += f" ({r['profile']})"
        if several_laws:
            backend += f" [{r.get('adaptation', '')}]"
        body.append([str(r.get("scenario", "")), backend] + [_cell(r.get(c), f) for _, c, f in COLUMNS])
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    def line(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))
    out = [line(head), "  ".join("-" * w for w in widths)]
    out += [line(b) for b in body]
    return "\n".join(out)
