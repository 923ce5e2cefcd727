"""Actuator: torque limit and an optional DC-motor model driven by voltage.

Ideal actuator: ``tau = clip(tau_cmd, -tau_max, tau_max)``.

DC motor (testbed, 12 V): the drive turns the commanded torque into a voltage with back-EMF
compensation from the *measured* wheel speed, ``V = R tau_cmd / Kt + Ke theta2_dot_meas``
(or, with ``actuator.command = "voltage"``, takes the controller's output as the voltage),
clipped to the supply; the motor then produces ``tau = Kt (V - Ke theta2_dot) / R`` from
the *true* speed (electrical time constant neglected, so the current is quasi-static).
The torque computed at t_k is held over the control period like the ideal one.

The log keeps the controller's output as ``u_cmd`` in the command's unit
(:func:`command_unit`) and ``tau_cmd`` always as a torque: under voltage command, the torque
that voltage asks for at the measured wheel speed, ``Kt (u_cmd - Ke theta2_dot_meas) / R``
(the drive's conversion inverted), before the supply clip.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from numba import njit

from sim_core.config.schema import ParamSpec, fspec
from sim_core.engine import layout as Lo

ACTUATOR_SPECS: tuple[ParamSpec, ...] = (
    fspec(
        "actuator.tau_max",
        math.inf,
        "torque limit (inf: none, as the paper's simulations)",
        "N m",
        "τmax",
        0.0,
        math.inf,
    ),
    ParamSpec("actuator.motor", "bool", False, "DC-motor model driven by voltage (testbed)"),
    fspec("actuator.v_supply", 12.0, "supply voltage (paper: 12 V)", "V", "V_s", 0.1, 1000.0),
    ParamSpec(
        "actuator.command",
        "choice",
        "torque",
        "with the motor: the controller's output is a torque (N m, the drive converts it) or the motor voltage (V)",
        choices=("torque", "voltage"),
    ),
    fspec("actuator.kt", 0.0302, "torque constant (assumption: a 150 W brushed DC motor)", "N m/A", "K_t", 1e-6, 100.0),
    fspec("actuator.ke", 0.0302, "back-EMF constant (equal to K_t in SI units)", "V s/rad", "K_e", 0.0, 100.0),
    fspec("actuator.resistance", 0.3, "winding resistance (assumption)", "ohm", "R", 1e-4, 1000.0),
)


def commands_voltage(cfg: Mapping[str, Any]) -> bool:
    """True when the controller's output is the motor voltage (motor model on, command voltage).

    A key missing from ``cfg`` counts as its default (no motor, torque command)."""
    return bool(cfg.get("actuator.motor", False)) and cfg.get("actuator.command", "torque") == "voltage"


def command_unit(cfg: Mapping[str, Any]) -> str:
    """Unit of the controller's output u_cmd (and of Upsilon): "V" or "N m"."""
    return "V" if commands_voltage(cfg) else "N m"


@njit(cache=True, nogil=True, error_model="numpy")
def commanded_torque(p: Any, u_cmd: float, th2d_meas: float) -> float:
    """The torque (N m) the controller's output asks for, before any limit (see the module)."""
    if p[Lo.P_MOTOR_ON] != 0.0 and p[Lo.P_CMD_VOLT] != 0.0:
        return p[Lo.P_KT] * (u_cmd - p[Lo.P_KE] * th2d_meas) / p[Lo.P_R]
    return u_cmd


@njit(cache=True, nogil=True, error_model="numpy")
def actuate(p: Any, tau_cmd: float, th2d_true: float, th2d_meas: float) -> tuple[float, float, float]:
    """Return (tau applied N m, voltage V, saturation direction -1/0/+1)."""
    sat = 0.0
    if p[Lo.P_MOTOR_ON] != 0.0:
        r = p[Lo.P_R]
        kt = p[Lo.P_KT]
        ke = p[Lo.P_KE]
        vs = p[Lo.P_V_SUPPLY]
        if p[Lo.P_CMD_VOLT] != 0.0:
            v = tau_cmd
        else:
            v = r * tau_cmd / kt + ke * th2d_meas
        if v > vs:
            v = vs
            sat = 1.0
        elif v < -vs:
            v = -vs
            sat = -1.0
        tau = kt * (v - ke * th2d_true) / r
    else:
        v = math.nan
        tau = tau_cmd
    tmax = p[Lo.P_TAU_MAX]
    if tau > tmax:
        tau = tmax
        sat = 1.0
    elif tau < -tmax:
        tau = -tmax
        sat = -1.0
    return tau, v, sat
