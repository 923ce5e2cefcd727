"""Memory of a run's log, estimated before it is allocated: bytes per row x rows, against a budget.

A log row is ``layout.N_L`` float64 columns (8 B each: 232 B with 29 columns). The CLI, the server's sessions and
compare all size their refusals with these functions, so one formula states what a run costs.
"""

from __future__ import annotations

import math
import re

from sim_core.config.schema import ConfigError
from sim_core.engine import layout as Lo

ROW_BYTES = Lo.N_L * 8
"""Bytes of one log row (one control step), B."""

_UNITS = {"": 1, "b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "kib": 2**10, "mib": 2**20, "gib": 2**30}
_SIZE = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?)\s*([a-zA-Z]*)\s*$")


def log_bytes(rows: int) -> int:
    """Bytes of a log of ``rows`` control steps, B."""
    return max(0, int(rows)) * ROW_BYTES


def rows_for(duration: float, dt: float) -> int:
    """Control steps of a run of ``duration`` s at control period ``dt`` s (as ``Simulation.run``)."""
    return max(0, round(duration / dt))


def rows_within(budget: int) -> int:
    """The most log rows that fit in ``budget`` bytes."""
    return max(0, int(budget) // ROW_BYTES)


def human(nbytes: float) -> str:
    """``nbytes`` as a short text in binary units (``201 GiB``, ``1 GiB``, ``540 KiB``)."""
    value = float(nbytes)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(value) < 1024 or unit == "TiB":
            return f"{value:.3g} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


def parse_size(text: str) -> int:
    """A byte count from ``"1GiB"``, ``"512 MB"``, ``"1000000"``; raises ValueError."""
    m = _SIZE.match(text)
    unit = m.group(2).lower() if m else ""
    if not m or unit not in _UNITS:
        raise ValueError(f"expected a size like 512MiB or 4GiB, got {text!r}")
    value = float(m.group(1)) * _UNITS[unit]
    if not math.isfinite(value):
        raise ValueError(f"size {text!r} is not finite")
    return int(value)


def describe(rows: int) -> str:
    """``"2.01 GiB (10,000,000 rows x 232 B)"``: the estimate in words."""
    return f"{human(log_bytes(rows))} ({rows:,} rows x {ROW_BYTES} B)"


class BudgetError(ConfigError):
    """A run whose log would not fit its byte budget; carries the estimate (rows, bytes) and the budget."""

    def __init__(self, key: str, rows: int, budget: int, what: str) -> None:
        self.rows = rows
        self.needed = log_bytes(rows)
        self.budget = budget
        super().__init__(key, f"{what} would need a log of {describe(rows)}, beyond the budget of {human(budget)}")

    def estimate(self) -> dict[str, int]:
        """JSON-ready estimate: rows, bytes needed, budget bytes, bytes per row."""
        return {"rows": self.rows, "bytes": self.needed, "budget": self.budget, "row_bytes": ROW_BYTES}


def check(rows: int, budget: int, key: str, what: str) -> None:
    """Raise :class:`BudgetError` naming ``key`` if ``rows`` log rows exceed ``budget`` bytes."""
    if log_bytes(rows) > budget:
        raise BudgetError(key, rows, budget, what)
