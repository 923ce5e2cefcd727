"""The run's log as CSV: a header row naming each column with its unit, then one row per control step.

The header reads ``t [s],theta1 [rad],...`` (``docs/csv.md`` describes every column, its unit
and its symbol in the paper); :func:`column_names` and :func:`read_csv` read both it and the
older header of bare names (``t,theta1,...``).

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
import re
from collections.abc import Iterator, Sequence
from typing import IO

import numpy as np

from sim_core.engine.layout import COLUMNS, L

# The Class-I names (issue 27, every system): q1 the unactuated coordinate, q2 the actuated one.
Q_ALIASES = {"q1": "theta1", "q1_dot": "theta1_dot", "q2": "theta2", "q2_dot": "theta2_dot"}
# The TORA's and the Acrobot's columns: the IWIP's log columns that mean something for them,
# the state named q1..q2_dot (in the system's units); the IWIP keeps its columns and adds the q names.
_OTHER_SYSTEM_COLUMNS = (
    ("t", "t"),
    *Q_ALIASES.items(),
    *((name, name) for name in ("tau", "u", "sigma", "k1", "k2", "w", "tau_cmd", "saturated")),
    *((name, name) for name in ("disturbance", "push_force", "d_matched")),
    *((f"{q}_meas", f"{theta}_meas") for q, theta in Q_ALIASES.items()),
    ("u_cmd", "u_cmd"),
)
_COORDINATE_UNITS = {"tora": ("m", "rad"), "acrobot": ("rad", "rad")}  # q1's and q2's


def csv_columns(system: str = "iwip") -> tuple[tuple[str, str], ...]:
    """The CSV's (name, log column) pairs for ``system`` (``system.name``)."""
    if system == "iwip":
        return (*((name, name) for name in COLUMNS), *Q_ALIASES.items())
    return _OTHER_SYSTEM_COLUMNS


def system_table(log: np.ndarray, system: str) -> tuple[list[str], np.ndarray]:
    """(names, rows) of ``log``'s :func:`csv_columns` for ``system``: the CSV's and the .mat's table."""
    pairs = csv_columns(system)
    return [name for name, _ in pairs], log[:, [L[source] for _, source in pairs]]


def _csv_units(system: str, command_unit: str) -> dict[str, str]:
    units = column_units(command_unit)
    named = {name: units[source] for name, source in csv_columns(system)}
    if system in _COORDINATE_UNITS:
        for q, unit in zip(("q1", "q2"), _COORDINATE_UNITS[system], strict=True):
            named[q] = named[f"{q}_meas"] = unit
            named[f"{q}_dot"] = named[f"{q}_dot_meas"] = f"{unit}/s"
        named["disturbance"] = "N" if system == "tora" else "N m"
    return named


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


def header(columns: Sequence[str] | None = None, command_unit: str = "N m", system: str | None = None) -> str:
    """The CSV header line of ``columns`` (default: ``layout.COLUMNS``, or :func:`csv_columns` of
    ``system``), each as ``name [unit]`` in ``system``'s units (``command_unit``: the controller
    output's, :func:`column_units`), with newline."""
    units = _csv_units(system or "iwip", command_unit)
    if columns is None:
        columns = COLUMNS if system is None else [name for name, _ in csv_columns(system)]
    return ",".join(f"{name} [{units[name]}]" for name in columns) + "\n"


_FIELD = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[[^\]]*\])?\s*$")


def column_names(line: str) -> list[str]:
    """The column names of a CSV header line, with units (``theta1 [rad]``) or without
    (``theta1``, the lab's header before units); raises ValueError naming a field that is neither."""
    names = []
    for i, field in enumerate(line.rstrip("\r\n").split(",")):
        m = _FIELD.match(field)
        if m is None:
            raise ValueError(f"CSV header field {i + 1} {field!r}: expected a column name, optionally with [unit]")
        names.append(m.group(1))
    return names


def read_csv(fh: IO[str]) -> tuple[list[str], np.ndarray]:
    """(column names, rows) of a CSV the lab wrote (either header, :func:`column_names`)."""
    names = column_names(fh.readline())
    rows = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=np.float64)
    if rows.size == 0:
        rows = np.empty((0, len(names)))
    if rows.shape[1] != len(names):
        raise ValueError(f"CSV rows have {rows.shape[1]} fields, the header names {len(names)}")
    return names, rows


def rows_to_csv(rows: np.ndarray, system: str | None = None) -> str:
    """Format log rows (n x len(COLUMNS)) as CSV lines without header: every column as it is,
    or :func:`csv_columns` of ``system``."""
    if rows.shape[0] == 0:
        return ""
    if system is not None:
        rows = system_table(rows, system)[1]
    buf = io.StringIO()
    np.savetxt(buf, rows, fmt=FLOAT_FORMAT, delimiter=",")
    return buf.getvalue()


def iter_csv(log: np.ndarray, chunk_rows: int = 5000, command_unit: str = "N m", system: str = "iwip") -> Iterator[str]:
    """Yield the CSV of ``system``'s columns (header first, ``command_unit`` as :func:`header`'s)
    in chunks, never holding the whole text in memory."""
    yield header(command_unit=command_unit, system=system)
    for start in range(0, log.shape[0], chunk_rows):
        yield rows_to_csv(log[start : start + chunk_rows], system)


def write_csv(log: np.ndarray, fh: IO[str], command_unit: str = "N m", system: str = "iwip") -> None:
    """Write the whole log as CSV to an open text file (``command_unit``: :func:`header`'s)."""
    for chunk in iter_csv(log, command_unit=command_unit, system=system):
        fh.write(chunk)
