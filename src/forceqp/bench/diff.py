"""``forceqp diff A B``: two bench or run folders compared cell by cell, with a CI gate.

A and B are folders holding a ``summary.csv`` (a bench folder: one row per cell; a run folder:
one row), or the ``summary.csv`` files themselves. Rows are matched on the key columns
:data:`KEY_COLUMNS` that both files have (``scenario``, ``solver``, ``profile``,
``adaptation`` and, once the summary has it, ``objective``); a key present in one file only
is listed as a cell *only in A* or *only in B*, a column present in one file only likewise.
Every other column both files share is compared on every matched cell:

- **text** (a column with a value that is not a number): equal when the two strings are equal;
- **numbers**: with a = A's value and b = B's, the absolute change is d = b − a and the
  relative change is |d| / |a| (0 when a = b, ∞ when a = 0 ≠ b); NaN equals NaN, ∞ equals ∞
  of the same sign, a NaN against a number is an infinite change;
- **timing** (:func:`is_timing`: a column with a ``us`` or ``ns`` part in its name —
  ``solve_us_median``, ``setup_us``, … — and ``deadline_misses``): the ratio r = b / a
  (1 when both are 0 or both NaN, ∞ when a = 0 < b, NaN when one side is NaN). Timing depends
  on the machine; the terminal table sums each timing column up (median, smallest and largest
  ratio) and lists single cells only past the gate (or all with ``--all``).

The gate (:class:`Gate`, ``--fail-above``) is a comma-separated list of ``name=value``::

    --fail-above rel=1e-6,abs=1e-9,timing=1.5

- ``rel=R`` and ``abs=E`` gate the non-timing numbers: a value *fails* when its relative change
  exceeds R **and** its absolute change exceeds E (a key left out puts no condition), i.e.
  |b − a| > max(E, R·|a|) with both given — so a value moving from 0 to 1e-12 passes
  ``rel=1e-6,abs=1e-9``. With ``rel`` or ``abs`` given, a text value that differs fails too.
- ``timing=T`` fails a timing value whose ratio b / a exceeds T (a slowdown by more than T×;
  a speed-up never fails) or is NaN against a number.

``--fail-on-missing`` also fails when a cell or a column is present in one side only.
:func:`compare` returns a :class:`Diff`; :meth:`Diff.failures` applies a gate;
:func:`format_diff` writes the terminal table. The CLI exits 1 when the gate fails, 0
otherwise, 2 on an error (:class:`~forceqp.errors.DiffError`: a missing folder or summary, a
file that is not a summary, duplicate keys, no cell in common, a malformed gate).
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from ..errors import DiffError

#: The columns rows are matched on, in this order, when both files have them.
KEY_COLUMNS: tuple[str, ...] = ("scenario", "solver", "profile", "adaptation", "objective")
#: Key columns every summary must have.
REQUIRED_KEYS: tuple[str, ...] = ("scenario", "solver")
#: Timing columns that are counts rather than durations.
TIMING_COUNTS: tuple[str, ...] = ("deadline_misses",)
#: The gate's names.
GATE_NAMES: tuple[str, ...] = ("rel", "abs", "timing")


def is_timing(column: str) -> bool:
    """Whether ``column`` is machine timing (compared as a ratio B/A): a ``us`` or ``ns`` part
    in its ``_``-separated name, or one of :data:`TIMING_COUNTS`."""
    return column in TIMING_COUNTS or bool({"us", "ns"} & set(column.split("_")))


# --------------------------------------------------------------------------------------
# reading


@dataclass(frozen=True)
class Summary:
    """One side of a diff: its file, its columns in order and its rows (text as written)."""

    path: Path
    columns: tuple[str, ...]
    rows: tuple[dict[str, str], ...]


def summary_path(target: str | os.PathLike) -> Path:
    """The ``summary.csv`` of a bench or run folder (or ``target`` itself if it is a file).

    Raises:
        DiffError: ``target`` does not exist, or is a folder without ``summary.csv``.
    """
    p = Path(target)
    if not p.exists():
        raise DiffError(f"'{target}' does not exist")
    if p.is_dir():
        p = p / "summary.csv"
        if not p.is_file():
            raise DiffError(f"'{target}' has no summary.csv (not a forceqp bench or run folder)")
    return p


def read(target: str | os.PathLike) -> Summary:
    """Read the summary of a bench or run folder (:func:`summary_path`).

    Raises:
        DiffError: no such folder or summary, an unreadable or empty file, a file without the
            :data:`REQUIRED_KEYS` columns, a row with the wrong number of fields.
    """
    p = summary_path(target)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            lines = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DiffError(f"cannot read '{p}': {exc}") from None
    if not lines:
        raise DiffError(f"'{p}' is empty")
    head = tuple(c.strip() for c in lines[0])
    missing = [k for k in REQUIRED_KEYS if k not in head]
    if missing:
        raise DiffError(f"'{p}' is not a forceqp summary: no column {', '.join(map(repr, missing))}")
    if len(set(head)) != len(head):
        raise DiffError(f"'{p}' repeats a column name")
    rows = []
    for n, fields in enumerate(lines[1:], start=2):
        if not fields:
            continue
        if len(fields) != len(head):
            raise DiffError(f"'{p}' line {n}: {len(fields)} fields, the header has {len(head)}")
        rows.append(dict(zip(head, fields)))
    return Summary(p, head, tuple(rows))


def _number(text: str) -> float | None:
    """The value of a numeric field ('' and 'nan' are NaN), None for text."""
    s = text.strip()
    if s == "":
        return math.nan
    try:
        return float(s)
    except ValueError:
        return None


# --------------------------------------------------------------------------------------
# comparing


@dataclass(frozen=True)
class Change:
    """One value that differs between A and B.

    Attributes:
        cell: the row's key values, in :attr:`Diff.key` order.
        column: the column.
        kind: ``"number"``, ``"timing"`` or ``"text"``.
        a, b: the values as written in A and B.
        abs_change: b − a (numbers and timing; NaN for text).
        rel_change: |b − a| / |a| (numbers and timing; ∞ when a = 0 ≠ b or one side NaN).
        ratio: b / a (timing only, NaN otherwise; :func:`timing_ratio`).
    """

    cell: tuple[str, ...]
    column: str
    kind: str
    a: str
    b: str
    abs_change: float = math.nan
    rel_change: float = math.nan
    ratio: float = math.nan


@dataclass(frozen=True)
class Diff:
    """The comparison of two summaries (:func:`compare`).

    Attributes:
        a, b: the two files.
        key: the key columns rows were matched on.
        matched: the cells (keys) present in both, in A's order.
        only_a, only_b: cells present in one side only.
        columns_only_a, columns_only_b: columns present in one side only.
        compared: number of non-timing values compared (matched cells × common non-key,
            non-timing columns); the timing values are the matched cells × :attr:`timing`'s columns.
        changes: every value that differs (timing included), in A's row and column order.
        timing: per timing column, the ratios b / a over the matched cells.
    """

    a: Path
    b: Path
    key: tuple[str, ...]
    matched: tuple[tuple[str, ...], ...]
    only_a: tuple[tuple[str, ...], ...]
    only_b: tuple[tuple[str, ...], ...]
    columns_only_a: tuple[str, ...]
    columns_only_b: tuple[str, ...]
    compared: int
    changes: tuple[Change, ...]
    timing: dict[str, tuple[float, ...]] = field(default_factory=dict)

    def failures(self, gate: "Gate", fail_on_missing: bool = False) -> list[str]:
        """One line per reason the gate fails (empty: it passes); see the module docstring."""
        out = []
        for c in self.changes:
            if gate.fails(c):
                out.append(f"{cell_label(c.cell)} {c.column}: {c.a} -> {c.b} ({describe(c)})")
        if fail_on_missing:
            out += [f"{cell_label(k)}: only in A" for k in self.only_a]
            out += [f"{cell_label(k)}: only in B" for k in self.only_b]
            out += [f"column {c}: only in A" for c in self.columns_only_a]
            out += [f"column {c}: only in B" for c in self.columns_only_b]
        return out


def timing_ratio(a: float, b: float) -> float:
    """b / a for a timing value: 1 when a = b (both 0, both NaN or the same ∞), ∞ when
    a = 0 < b, NaN when exactly one side is NaN."""
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 1.0
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if a == 0.0:
        return math.inf if b > 0 else -math.inf
    return b / a


def _same_number(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _changes_of_numbers(a: float, b: float) -> tuple[float, float]:
    """(b − a, |b − a| / |a|) with the module docstring's conventions for 0, NaN and ∞."""
    if math.isnan(a) or math.isnan(b) or math.isinf(a) or math.isinf(b):
        return (b - a if not (math.isnan(a) or math.isnan(b)) else math.nan), math.inf
    d = b - a
    return d, (abs(d) / abs(a) if a != 0 else math.inf)


def compare(a: str | os.PathLike, b: str | os.PathLike) -> Diff:
    """Compare the summaries of two bench or run folders cell by cell (module docstring).

    Raises:
        DiffError: a side cannot be read (:func:`read`), a side repeats a key, or the two
            have no cell in common.
    """
    sa, sb = read(a), read(b)
    key = tuple(k for k in KEY_COLUMNS if k in sa.columns and k in sb.columns)

    def index(s: Summary) -> dict[tuple[str, ...], dict[str, str]]:
        out: dict[tuple[str, ...], dict[str, str]] = {}
        for r in s.rows:
            k = tuple(r[c] for c in key)
            if k in out:
                raise DiffError(f"'{s.path}' has two rows for the cell {cell_label(k)} "
                                f"(matched on {', '.join(key)})")
            out[k] = r
        return out

    ia, ib = index(sa), index(sb)
    matched = tuple(k for k in ia if k in ib)
    if not matched:
        raise DiffError(f"'{sa.path}' ({len(ia)} rows) and '{sb.path}' ({len(ib)} rows) have no cell in "
                        f"common (matched on {', '.join(key)})")
    common = [c for c in sa.columns if c in sb.columns and c not in key]
    numeric = {c for c in common
               if all(_number(ia[k][c]) is not None and _number(ib[k][c]) is not None for k in matched)}
    changes: list[Change] = []
    timing: dict[str, list[float]] = {c: [] for c in common if c in numeric and is_timing(c)}
    for k in matched:
        ra, rb = ia[k], ib[k]
        for c in common:
            ta, tb = ra[c], rb[c]
            if c not in numeric:
                if ta != tb:
                    changes.append(Change(k, c, "text", ta, tb))
                continue
            x, y = _number(ta), _number(tb)
            assert x is not None and y is not None
            if c in timing:
                r = timing_ratio(x, y)
                timing[c].append(r)
                if not _same_number(x, y):
                    d, rel = _changes_of_numbers(x, y)
                    changes.append(Change(k, c, "timing", ta, tb, d, rel, r))
            elif not _same_number(x, y):
                d, rel = _changes_of_numbers(x, y)
                changes.append(Change(k, c, "number", ta, tb, d, rel))
    return Diff(a=sa.path, b=sb.path, key=key, matched=matched,
                only_a=tuple(k for k in ia if k not in ib), only_b=tuple(k for k in ib if k not in ia),
                columns_only_a=tuple(c for c in sa.columns if c not in sb.columns),
                columns_only_b=tuple(c for c in sb.columns if c not in sa.columns),
                compared=len(matched) * (len(common) - len(timing)), changes=tuple(changes),
                timing={c: tuple(v) for c, v in timing.items()})


# --------------------------------------------------------------------------------------
# the gate


@dataclass(frozen=True)
class Gate:
    """``--fail-above`` thresholds (module docstring); None: no condition of that name."""

    rel: float | None = None
    abs: float | None = None
    timing: float | None = None

    @classmethod
    def parse(cls, text: str) -> "Gate":
        """``"rel=1e-6,abs=1e-9,timing=1.5"`` → Gate; any subset of the names, in any order.

        Raises:
            DiffError: an unknown or repeated name, a value that is not a number ≥ 0 (for
                ``timing``, > 0), an empty list.
        """
        values: dict[str, float] = {}
        for part in text.split(","):
            name, sep, value = (s.strip() for s in part.partition("="))
            if not name and not sep:
                continue
            if not sep or name not in GATE_NAMES:
                raise DiffError(f"--fail-above: expected name=value with name one of {', '.join(GATE_NAMES)}, "
                                f"got {part.strip()!r}")
            if name in values:
                raise DiffError(f"--fail-above: {name} given twice")
            try:
                v = float(value)
            except ValueError:
                raise DiffError(f"--fail-above: {name} must be a number, got {value!r}") from None
            if not math.isfinite(v) or v < 0 or (name == "timing" and v == 0):
                raise DiffError(f"--fail-above: {name} must be a finite number "
                                f"{'> 0' if name == 'timing' else '>= 0'}, got {value!r}")
            values[name] = v
        if not values:
            raise DiffError(f"--fail-above: no threshold given (e.g. rel=1e-6,abs=1e-9,timing=1.5), got {text!r}")
        return cls(**values)

    @property
    def gates_values(self) -> bool:
        """Whether the non-timing values (numbers and text) are gated."""
        return self.rel is not None or self.abs is not None

    def fails(self, c: Change) -> bool:
        """Whether the change ``c`` is past this gate."""
        if c.kind == "timing":
            return self.timing is not None and (math.isnan(c.ratio) or c.ratio > self.timing)
        if not self.gates_values:
            return False
        if c.kind == "text":
            return True
        over_abs = self.abs is None or not (abs(c.abs_change) <= self.abs)  # NaN is over
        over_rel = self.rel is None or c.rel_change > self.rel
        return over_abs and over_rel

    def __str__(self) -> str:
        return ",".join(f"{n}={getattr(self, n):g}" for n in GATE_NAMES if getattr(self, n) is not None)


# --------------------------------------------------------------------------------------
# the terminal table


def cell_label(cell: Sequence[str]) -> str:
    """``circle/reference/default/chapter``."""
    return "/".join(cell)


def _g(v: float) -> str:
    return f"{v:+.3g}" if math.isfinite(v) else str(v)


def describe(c: Change) -> str:
    """The change in words: ``+6.25% (+1e-07)`` (relative, absolute), ``from 0 (+3e-12)``,
    ``NaN on one side``, ``×1.26`` (timing), ``text``."""
    if c.kind == "text":
        return "text"
    if c.kind == "timing":
        return f"×{c.ratio:.3g}" if math.isfinite(c.ratio) else f"×{c.ratio}"
    if math.isnan(c.abs_change):
        return "NaN on one side"
    if not math.isfinite(c.rel_change):
        return f"from 0 ({_g(c.abs_change)})" if math.isfinite(c.abs_change) else _g(c.abs_change)
    return f"{'-' if c.abs_change < 0 else '+'}{c.rel_change * 100:.3g}% ({_g(c.abs_change)})"


def _median(values: Sequence[float]) -> float:
    v = sorted(values)
    n = len(v)
    return math.nan if n == 0 else (v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2]))


def format_diff(d: Diff, gate: Gate | None = None, show_all: bool = False, limit: int = 50) -> str:
    """The terminal report: a count line, the differing values (timing cells only past the
    gate unless ``show_all``), a line per timing column (median, smallest, largest ratio), the
    cells and columns present in one side only. At most ``limit`` lines per table
    (``show_all``: no limit)."""
    gate = gate or Gate()
    values = [c for c in d.changes if c.kind != "timing"]
    timing = [c for c in d.changes if c.kind == "timing" and (show_all or gate.fails(c))]
    n_timing = sum(1 for c in d.changes if c.kind == "timing")
    out = [f"A = {d.a}, B = {d.b}: {len(d.matched)} cells matched on ({', '.join(d.key)}), "
           f"{len(d.only_a)} only in A, {len(d.only_b)} only in B; {len(values)} of {d.compared} values "
           f"differ, {n_timing} of {len(d.matched) * len(d.timing)} timing values"]

    def table(changes: list[Change]) -> list[str]:
        shown = changes if show_all else changes[:limit]
        rows = [("cell", "column", "A", "B", "change", "")]
        rows += [(cell_label(c.cell), c.column, c.a, c.b, describe(c), "FAIL" if gate.fails(c) else "")
                 for c in shown]
        w = [max(len(r[i]) for r in rows) for i in range(5)]
        lines = ["  " + "  ".join(x.ljust(w[i]) if i < 2 else x.rjust(w[i]) if i < 5 else x
                                  for i, x in enumerate(r)).rstrip() for r in rows]
        if len(shown) < len(changes):
            lines.append(f"  … and {len(changes) - len(shown)} more (--all lists them)")
        return lines

    if values:
        out += ["", "values that differ:", *table(values)]
    if d.timing:
        out += ["", "timing, B/A over the matched cells (median [smallest, largest]):"]
        w = max(len(c) for c in d.timing)
        for c, r in d.timing.items():
            fin = [x for x in r if not math.isnan(x)]
            span = f"[×{min(fin):.3g}, ×{max(fin):.3g}]" if fin else "[—]"
            out.append(f"  {c.ljust(w)}  ×{_median(fin):.3g} {span}" if fin else f"  {c.ljust(w)}  — (NaN)")
    if timing:
        out += ["", "timing cells" + ("" if show_all else f" past timing={gate.timing:g}") + ":", *table(timing)]
    for what, items in (("cells only in A", [cell_label(k) for k in d.only_a]),
                        ("cells only in B", [cell_label(k) for k in d.only_b]),
                        ("columns only in A", list(d.columns_only_a)),
                        ("columns only in B", list(d.columns_only_b))):
        if items:
            out += ["", f"{what} ({len(items)}):"]
            shown = items if show_all else items[:limit]
            out += [f"  {x}" for x in shown]
            if len(shown) < len(items):
                out.append(f"  … and {len(items) - len(shown)} more (--all lists them)")
    return "\n".join(out)
