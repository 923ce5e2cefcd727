"""The run's log as CSV: a header row, then one row per control step from t = 0.

Columns (``layout.COLUMNS``), SI units: t (s); theta1, theta2 (rad); theta1_dot,
theta2_dot (rad/s); tau, tau_cmd, Upsilon, disturbance, d_matched (N m); u (rad/s^2);
sigma, theta1d (rad); k1, k2, w (controller units); z1 (kg m^2/s), z2 = theta1 (rad),
z3 = theta2_dot (rad/s); Theta (kg m^2); voltage (V, nan without the motor model);
saturated (0/1); push_force (N); *_meas: what the sensors report.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from typing import IO

import numpy as np

from .layout import COLUMNS

FLOAT_FORMAT = "%.10g"


def header() -> str:
    """The CSV header line, with newline."""
    return ",".join(COLUMNS) + "\n"


def rows_to_csv(rows: np.ndarray) -> str:
    """Format rows (n x len(COLUMNS)) as CSV lines without header."""
    if rows.shape[0] == 0:
        return ""
    buf = io.StringIO()
    np.savetxt(buf, rows, fmt=FLOAT_FORMAT, delimiter=",")
    return buf.getvalue()


def iter_csv(log: np.ndarray, chunk_rows: int = 5000) -> Iterator[str]:
    """Yield the CSV (header first) in chunks, never holding the whole text in memory."""
    yield header()
    for start in range(0, log.shape[0], chunk_rows):
        yield rows_to_csv(log[start : start + chunk_rows])


def write_csv(log: np.ndarray, fh: IO[str]) -> None:
    """Write the whole log as CSV to an open text file."""
    for chunk in iter_csv(log):
        fh.write(chunk)
