"""MATLAB ``.mat`` export (scipy.io.savemat, format 5) of a run's log and of a sweep's table.

Layout, the same for both: one variable per column, named as the CSV's column where that
is a valid MATLAB identifier (``theta1_dot``) and otherwise made one (``uncertainty.dI``
becomes ``uncertainty_dI``); ``columns``, a cell array of the CSV's column names in order;
``variables``, a cell array of the variable holding each column; ``meta``, a struct (preset,
controller, dt in s, ...). Numeric columns are double column vectors (NaN where the CSV is
empty); text columns are cell arrays of char. In MATLAB::

    S = load('run.mat'); plot(S.t, S.theta1); S.meta.dt
"""

from __future__ import annotations

import io
import keyword
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
import scipy.io

from sim_core.io import mat_cells

RESERVED = ("columns", "variables", "meta")
MAX_NAME = 63  # MATLAB's namelengthmax


def matlab_name(name: str, taken: set[str] | None = None) -> str:
    """A valid MATLAB variable name for ``name``, unique among ``taken`` (which it joins)."""
    out = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not out or not out[0].isalpha():
        out = "x" + out
    if keyword.iskeyword(out) or out in RESERVED:
        out += "_"
    out = out[:MAX_NAME]
    if taken is not None:
        base, i = out, 2
        while out in taken:
            suffix = f"_{i}"
            out = base[: MAX_NAME - len(suffix)] + suffix
            i += 1
        taken.add(out)
    return out


def _cell(items: Sequence[str]) -> np.ndarray:
    arr = np.empty((len(items), 1), dtype=object)
    for i, s in enumerate(items):
        arr[i, 0] = s
    return arr


def _meta(meta: Mapping[str, Any]) -> dict[str, Any]:
    taken: set[str] = set()
    clean: dict[str, Any] = {}
    for k, v in meta.items():
        clean[matlab_name(k, taken)] = "" if v is None else v
    return clean


def save_columns(
    path: str | Path | IO[bytes], columns: Sequence[str], data: Sequence[Any], meta: Mapping[str, Any]
) -> None:
    """Write ``columns`` (names) with ``data`` (one array or list per column) and ``meta``."""
    if len(columns) != len(data):
        raise ValueError("one data column per name")
    taken: set[str] = set(RESERVED)
    names = [matlab_name(c, taken) for c in columns]
    mdict: dict[str, Any] = {}
    for name, col in zip(names, data, strict=True):
        mdict[name] = col
    mdict["columns"] = _cell(list(columns))
    mdict["variables"] = _cell(names)
    mdict["meta"] = _meta(meta)
    parts = [_savemat_bytes({})]  # the file's 128-byte header, then each variable in order
    for name, value in mdict.items():
        if _is_text_cell(value):  # (scipy's own bytes for these, 10x faster: sim_core/io/mat_cells.py)
            parts.append(mat_cells.cell_variable(name, value[:, 0]))
        else:
            parts.append(_savemat_bytes({name: value})[HEADER_BYTES:])
    if isinstance(path, str | Path):
        Path(path).write_bytes(b"".join(parts))
    else:
        path.write(b"".join(parts))


HEADER_BYTES = 128  # a format-5 MAT-file's header: text, subsystem offset, version, endianness


def _savemat_bytes(mdict: Mapping[str, Any]) -> bytes:
    """The file ``scipy.io.savemat`` writes of ``mdict`` (compressed, 1-D as columns)."""
    buf = io.BytesIO()
    scipy.io.savemat(buf, dict(mdict), oned_as="column", do_compression=True)
    return buf.getvalue()


def _is_text_cell(value: Any) -> bool:
    """True for an n x 1 object array of str (as :func:`_cell` makes)."""
    if not (isinstance(value, np.ndarray) and value.dtype == object and value.ndim == 2 and value.shape[1] == 1):
        return False
    return all(isinstance(v, str) for v in value[:, 0])


def save_log(path: str | Path | IO[bytes], log: np.ndarray, columns: Sequence[str], meta: Mapping[str, Any]) -> None:
    """A run's log (rows x ``columns``, float64) as one double vector per column."""
    if log.ndim != 2 or log.shape[1] != len(columns):
        raise ValueError(f"log has shape {log.shape}, expected (n, {len(columns)})")
    data = [np.ascontiguousarray(log[:, j], dtype=np.float64) for j in range(log.shape[1])]
    save_columns(path, columns, data, meta)


def save_table(path: str | Path, header: Sequence[str], rows: Sequence[Sequence[Any]], meta: Mapping[str, Any]) -> None:
    """A table (rows of numbers, None or text) as one vector or cell array per column.

    A column holding any text is a cell array of char (None as ''); otherwise a double
    vector (None as NaN, booleans as 0/1).
    """
    data: list[Any] = []
    for j in range(len(header)):
        col = [r[j] for r in rows]
        if any(isinstance(v, str) for v in col):
            data.append(_cell(["" if v is None else str(v) for v in col]))
        else:
            data.append(np.array([np.nan if v is None else float(v) for v in col], dtype=np.float64))
    save_columns(path, header, data, meta)
