"""Output files of forceqp: atomic writes and a fast CSV writer for traces.

Every file forceqp writes goes through :func:`atomic_write_bytes`: the content is written to a
temporary file in the destination folder, flushed and fsync'ed, then moved over the
destination with :func:`os.replace` (atomic on POSIX and Windows). A kill at any moment
leaves either the old file or the new one, never a truncated file.

:func:`write_csv` formats a ``pandas.DataFrame`` (or a mapping of equal-length columns) with
one ``%``-format per column (``%.12g`` for floats, ``%d`` for integers, ``%s`` otherwise),
applied to blocks of rows in a single C-level formatting call. On a 30,000 × 40 trace it takes
≈ 0.3 s where ``DataFrame.to_csv(float_format=...)`` takes ≈ 1.7 s and ``numpy.savetxt``
is slower still (measured on the 2-core benchmark machine, random data, the worst case).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import OutputError

#: Float format of CSV output: 12 significant digits (relative resolution 1e-12).
FLOAT_FORMAT = "%.12g"
_BLOCK_ROWS = 2000


def _file_mode() -> int:
    """Mode of new files under the current umask (mkstemp's files are 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_MODE = _file_mode()


def ensure_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` (and parents) if needed and check it is a writable folder.

    Raises:
        OutputError: the folder cannot be created or written (e.g. a path under a file).
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as exc:
        raise OutputError(f"cannot create output folder '{p}': {exc.strerror or exc}") from None
    if not p.is_dir():
        raise OutputError(f"output path '{p}' is not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutputError(f"output folder '{p}' is not writable")
    return p


def check_writable_target(path: str | os.PathLike) -> Path:
    """Check, without creating anything, that folder ``path`` could be created and written.

    Walks up to the closest existing ancestor: it must be a writable folder (a file in the
    way, e.g. ``file.txt/out``, is an error). Raises :class:`OutputError`.
    """
    p = Path(path).absolute()
    cur = p
    while not cur.exists():
        if cur.parent == cur:
            break
        cur = cur.parent
    if cur.exists() and not cur.is_dir():
        what = "is" if cur == p else f"is under '{cur}', which is"
        raise OutputError(f"output folder '{path}' {what} a file, not a folder")
    if not os.access(cur, os.W_OK | os.X_OK):
        raise OutputError(f"output folder '{path}' is not writable (no write permission on '{cur}')")
    return p


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder + os.replace)."""
    p = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as exc:
        raise OutputError(f"cannot write '{p}': {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _MODE)
        os.replace(tmp, p)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write '{p}': {exc.strerror or exc}") from None
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


#: The one NaN convention of forceqp's JSON files: strict JSON, with the non-finite floats
#: written as these strings and read back as floats by :func:`read_json`.
NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def jsonable(value: Any, sort_keys: bool = False) -> Any:
    """``value`` as plain JSON data: dataclasses unfolded into their fields, numpy scalars and
    arrays into Python values, non-finite floats into the strings of :data:`NON_FINITE`, any
    other object into its ``str``; mapping keys sorted when ``sort_keys``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name), sort_keys) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        items = sorted(value.items(), key=lambda kv: str(kv[0])) if sort_keys else value.items()
        return {str(k): jsonable(v, sort_keys) for k, v in items}
    if isinstance(value, (list, tuple)):
        return [jsonable(v, sort_keys) for v in value]
    if isinstance(value, np.ndarray):
        return [jsonable(v, sort_keys) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isfinite(v):
            return v
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if value is None or isinstance(value, str):
        return value
    return str(value)


def json_text(obj: Any, indent: int | None = 2) -> str:
    """``obj`` as strict JSON text (:func:`jsonable`), the one JSON writer."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented strict JSON (:func:`json_text`), atomically."""
    atomic_write_text(path, json_text(obj))


def _finite_back(value: Any) -> Any:
    if isinstance(value, str):
        return NON_FINITE.get(value, value)
    if isinstance(value, list):
        return [_finite_back(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite_back(v) for k, v in value.items()}
    return value


def read_json(path: str | os.PathLike) -> Any:
    """A JSON file written by :func:`write_json`, the strings of :data:`NON_FINITE` read back
    as floats (files with bare NaN/Infinity, as older records have, read too)."""
    with open(path, encoding="utf-8") as fh:
        return _finite_back(json.load(fh))


def _column_lists(columns: Sequence[str], frame: Any, float_format: str) -> tuple[list[str], list[list]]:
    fmts: list[str] = []
    lists: list[list] = []
    for c in columns:
        v = np.asarray(frame[c])
        if v.dtype.kind == "f":
            fmts.append(float_format)
        elif v.dtype.kind in "iub":
            fmts.append("%d")
            v = v.astype(np.int64)
        else:
            fmts.append("%s")
            v = v.astype(str)
        lists.append(v.tolist())
    return fmts, lists


def format_csv(frame: Any, columns: Sequence[str] | None = None, float_format: str = FLOAT_FORMAT) -> str:
    """CSV text (header + rows) of a DataFrame or a mapping of equal-length columns.

    Floats are written with ``float_format`` (default ``%.12g``; ``%r`` gives the shortest
    exact repr, always with a '.' or an exponent, so float columns read back as floats;
    ``nan``, ``inf`` as Python spells them, which ``pandas.read_csv`` reads back), integers
    with ``%d``, anything else with ``%s`` (no quoting: values must not contain commas or
    newlines).
    """
    cols = list(frame.columns) if columns is None and hasattr(frame, "columns") else list(columns or frame)
    header = ",".join(cols) + "\n"
    if not cols:
        return header
    fmts, lists = _column_lists(cols, frame, float_format)
    nrows = len(lists[0])
    if nrows == 0:
        return header
    ncols = len(cols)
    obj = np.empty((nrows, ncols), dtype=object)
    for j, values in enumerate(lists):
        obj[:, j] = values
    flat = obj.ravel().tolist()
    row_fmt = ",".join(fmts) + "\n"
    parts = [header]
    for start in range(0, nrows, _BLOCK_ROWS):
        k = min(_BLOCK_ROWS, nrows - start)
        parts.append((row_fmt * k) % tuple(flat[start * ncols:(start + k) * ncols]))
    return "".join(parts)


def write_csv(path: str | os.PathLike, frame: Any, columns: Sequence[str] | None = None,
              float_format: str = FLOAT_FORMAT) -> None:
    """Write ``frame`` as CSV to ``path`` atomically (see :func:`format_csv`)."""
    atomic_write_text(path, format_csv(frame, columns, float_format))


def remove_stale_temp(folder: str | os.PathLike) -> None:
    """Delete temporary files (``.<name>.*.tmp``) a killed writer left in ``folder``."""
    for p in Path(folder).glob(".*.tmp"):
        try:
            p.unlink()
        except OSError:
            pass
