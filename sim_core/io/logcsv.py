"""The run's log as CSV: a header row, then one row per control step from t = 0.

Columns (``layout.COLUMNS``), SI units (:func:`column_units`): t (s); theta1, theta2 (rad);
theta1_dot, theta2_dot (rad/s); tau (applied), tau_cmd (commanded), disturbance, d_matched
(N m); u (rad/s^2); sigma, theta1d (rad); k1, k2, w (controller units); z1 (the true
momentum, the simulated plant's I), z1_model (the controller's: the model's I on the
measured rates) (kg m^2/s); z2 = theta1 (rad), z3 = theta2_dot (rad/s); voltage (V, nan
without the motor model); saturated (0/1); push_force (N); *_meas: what the sensors report.
u_cmd is the controller's output, Theta and Upsilon the gains of tau = Theta u + Upsilon
that produce it: N m, kg m^2 and N m under torque command; V, V s^2/rad and V when the
controller commands the motor voltage (``actuator.command = "voltage"`` with the motor).
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from typing import IO

import numpy as np

from sim_core.engine.layout import COLUMNS

FLOAT_FORMAT = "%.10g"

_UNITS = {
    "t": "s",
    "theta1": "rad",
    "theta1_dot": "rad/s",
    "theta2": "rad",
    "theta2_dot": "rad/s",
    "tau": "N m",
    "u": "rad/s^2",
    "sigma": "rad",
    "k1": "controller units",
    "k2": "controller units",
    "w": "controller units",
    "theta1d": "rad",
    "z1": "kg m^2/s",
    "z2": "rad",
    "z3": "rad/s",
    "tau_cmd": "N m",
    "voltage": "V",
    "saturated": "0/1",
    "disturbance": "N m",
    "push_force": "N",
    "d_matched": "N m",
    "theta1_meas": "rad",
    "theta1_dot_meas": "rad/s",
    "theta2_meas": "rad",
    "theta2_dot_meas": "rad/s",
    "z1_model": "kg m^2/s",
}


def column_units(command_unit: str = "N m") -> dict[str, str]:
    """Unit of every log column; ``command_unit`` ("N m" or "V") is the controller output's."""
    per_command = {"N m": ("N m", "kg m^2"), "V": ("V", "V s^2/rad")}
    if command_unit not in per_command:
        raise ValueError(f"command unit {command_unit!r}: expected 'N m' or 'V'")
    out_unit, theta_unit = per_command[command_unit]
    units = {**_UNITS, "u_cmd": out_unit, "Theta": theta_unit, "Upsilon": out_unit}
    return {name: units[name] for name in COLUMNS}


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
