"""A study's table kept for ``runs.mat`` as typed columns: 9 bytes a number, a reference to a shared string a text."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

# what a cell held, so a column that turns out to hold text writes each cell as str(value) would
_FLOAT, _NONE, _INT, _BOOL, _TEXT = 0, 1, 2, 3, 4


class TableColumns:
    """The cells of rows added in turn, column by column, for :func:`sim_core.io.matio.save_columns`;
    :meth:`data` gives what :func:`sim_core.io.matio.save_table` of the same rows writes (a column
    holding any text: a cell array of ``str(value)``, None as ''; otherwise doubles, None as NaN)."""

    def __init__(self, n_columns: int, capacity: int = 1024) -> None:
        self.n = 0
        self._num = np.empty((n_columns, capacity))  # column-major: a column is contiguous
        self._kind = np.empty((n_columns, capacity), dtype=np.int8)
        self._text: list[np.ndarray | None] = [None] * n_columns  # a column's texts, once it has one
        self._interned: dict[str, str] = {}

    def add(self, rows: Sequence[Sequence[Any]]) -> None:
        """Append ``rows`` (each one cell per column)."""
        need = self.n + len(rows)
        if need > self._num.shape[1]:
            cap = max(need, 2 * self._num.shape[1])
            self._num = _grown(self._num, cap)
            self._kind = _grown(self._kind, cap)
            self._text = [None if t is None else np.resize(t, cap) for t in self._text]
        for row in rows:
            for j, v in enumerate(row):
                self._set(self.n, j, v)
            self.n += 1

    def _set(self, i: int, j: int, v: Any) -> None:
        if v is None:
            self._kind[j, i], self._num[j, i] = _NONE, np.nan
        elif isinstance(v, str):
            self._kind[j, i], self._num[j, i] = _TEXT, np.nan
            texts = self._text[j]
            if texts is None:
                texts = self._text[j] = np.empty(self._num.shape[1], dtype=object)
            texts[i] = self._interned.setdefault(v, v)
        elif isinstance(v, bool):
            self._kind[j, i], self._num[j, i] = _BOOL, float(v)
        elif isinstance(v, int):
            if abs(v) > 2**53:
                raise ValueError(f"integer {v} does not fit a double exactly")
            self._kind[j, i], self._num[j, i] = _INT, float(v)
        else:
            self._kind[j, i], self._num[j, i] = _FLOAT, float(v)

    def column(self, j: int) -> list[Any]:
        """Column ``j``'s cells as they were added."""
        return [self._cell(i, j) for i in range(self.n)]

    def _cell(self, i: int, j: int) -> Any:
        kind = self._kind[j, i]
        if kind == _NONE:
            return None
        if kind == _TEXT:
            texts = self._text[j]
            assert texts is not None
            return texts[i]
        v = float(self._num[j, i])
        return bool(v) if kind == _BOOL else int(v) if kind == _INT else v

    def data(self) -> list[Any]:
        """One array per column as :func:`sim_core.io.matio.save_table` makes it (numbers: views)."""
        out: list[Any] = []
        for j in range(self._num.shape[0]):
            if self._text[j] is not None:
                cells = np.empty((self.n, 1), dtype=object)
                for i in range(self.n):
                    v = self._cell(i, j)
                    cells[i, 0] = "" if v is None else str(v)
                out.append(cells)
            else:
                out.append(self._num[j, : self.n])
        return out


def _grown(a: np.ndarray, capacity: int) -> np.ndarray:
    """``a`` (columns x rows) with room for ``capacity`` rows, its rows kept."""
    out = np.empty((a.shape[0], capacity), dtype=a.dtype)
    out[:, : a.shape[1]] = a
    return out
