"""The columns of the lab's CSV and .mat of a run: the CLI's (``logcsv.csv_columns``): the IWIP's log columns and q1..q2_dot, another system's q1..q2_dot table."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from sim_core.engine import layout as Lo
from sim_core.io.logcsv import csv_columns, header, system_table


def table_system(config: Mapping[str, Any]) -> str:
    """The system whose CSV columns (``logcsv.csv_columns``) a run of ``config`` exports, as
    ``iwip-lab simulate --out`` does: the IWIP's every column of ``layout.COLUMNS`` then its q
    names (``docs/csv.md``); None given to the functions below: the log's columns only."""
    return str(config.get("system.name", "iwip"))


def table_names(system: str | None) -> list[str]:
    """The export's column names, in order, for ``system`` (:func:`table_system`)."""
    return list(Lo.COLUMNS) if system is None else [name for name, _ in csv_columns(system)]


def table_name(column: str, system: str | None) -> str:
    """The export's name for log column ``column`` (theta1 is q1 for a system not the IWIP), else ``column``."""
    if system is not None:  # (the IWIP's log columns come first under their own names)
        return next((name for name, source in csv_columns(system) if source == column), column)
    return column


def table_rows(log: np.ndarray, system: str | None) -> np.ndarray:
    """``log``'s rows (n x len(COLUMNS)) as the export's columns for ``system``."""
    return log if system is None else system_table(log, system)[1]


def table_header(system: str | None, command_unit: str, names: list[str] | None = None) -> str:
    """The CSV header line of ``names`` (default: all of :func:`table_names`) with their units for ``system``."""
    return header(names or table_names(system), command_unit, system=system)
