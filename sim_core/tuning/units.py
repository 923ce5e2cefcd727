"""The unit of each quantity a tuning step's readout or a try reports (rad, s, N m/s...); the
figures of q1 in its system's unit (the TORA's in m: :func:`units_of`'s ``system``)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from sim_core import metrics as metrics_mod
from sim_core.config.values import REGISTRY
from sim_core.tuning.tries import A, frame_for

DIMENSIONLESS = "1"  # the schema's unit of a pure number (a ratio, the cost J); the page writes none

# :func:`sim_core.tuning.tries.run_metrics`'s own figures (those of sim_core.metrics.compute
# come with sim_core.metrics.units)
RUN_METRIC_UNITS = {
    "settle_band": "rad",
    "recovery_time": "s",
    "convergence_time": "s",
    "saturated_fraction": DIMENSIONLESS,  # share of control steps at the voltage or torque limit
    "peak_voltage": "V",
    "tail_max_abs_theta1": "rad",
    "theta1_0": "rad",
    "moved_at": "s",
    "min_abs_theta1_before_push": "rad",
    "max_abs_theta1_before_push": "rad",
}

# the readouts' own names for quantities of the schema (step 1's plant, step 4's Theta, ...)
SCHEMA_NAMES = {
    "I": "plant.I",
    "i2": "plant.i2",
    "m0": "plant.m0",
    "g": "plant.g",
    "Theta_set": A + "Theta",
    "Upsilon_set": A + "Upsilon",  # the amplitude of Upsilon sin(theta1)
}

# the readouts' quantities not in the schema nor in a run's metrics
READOUT_UNITS = {
    "min_abs_theta1": "rad",
    "max_abs_theta1": "rad",
    "cost": DIMENSIONLESS,  # J = ISE/ISE_f + IAE/IAE_f + T_c/T_c,f
    "kept_cost": DIMENSIONLESS,
}

# step 8's checks (sim_core.tuning.criteria.Satisfactory.check): the unit of each one's value and limit
CHECK_UNITS = {
    "balanced": "rad",  # its value is the largest |theta1| over the run's last TAIL s
    "settling_time": "s",
    "recovery_time": "s",
    "ise": "rad^2 s",
    "iae": "rad s",
    "chattering": "N m/s",
    "saturated_fraction": DIMENSIONLESS,
}


# the figures of q1 (the log's first column), written above in the IWIP's rad: another system's
# are in its q1's unit (the TORA's m); step 8's checks of q1 likewise
Q1_FIGURES = frozenset(
    {
        "ise",
        "iae",
        "ise_after_push",
        "iae_after_push",
        "final_theta1",
        "max_abs_theta1",
        "min_abs_theta1",
        "settle_band",
        "tail_max_abs_theta1",
        "theta1_0",
        "min_abs_theta1_before_push",
        "max_abs_theta1_before_push",
    }
)
Q1_CHECKS = frozenset({"balanced", "ise", "iae"})


def q1_unit(unit: str, unit_q1: str) -> str:
    """``unit`` (one written with the IWIP's rad for q1, as "rad^2 s") with q1's ``unit_q1`` instead."""
    return " ".join(unit_q1 + part.removeprefix("rad") if part.startswith("rad") else part for part in unit.split())


def metric_units(system: str = "iwip", command_unit: str = "N m") -> dict[str, str]:
    """:func:`sim_core.metrics.units` (``command_unit``: u_cmd's, "N m" or "V") with the figures
    of q1 in ``system``'s unit of q1 (the TORA's ISE in m^2 s): what a run's metrics are in."""
    unit_q1 = frame_for(system).unit
    return {k: q1_unit(u, unit_q1) if k in Q1_FIGURES else u for k, u in metrics_mod.units(command_unit).items()}


def unit_of(name: str) -> str | None:
    """The unit of the readout or metric ``name`` (a dotted configuration key, a short gain name
    such as ``omega1`` or a metric's name); None for what has none (a flag, a text, a count)."""
    if name in READOUT_UNITS:
        return READOUT_UNITS[name]
    if name in RUN_METRIC_UNITS:
        return RUN_METRIC_UNITS[name]
    compute_units = metrics_mod.units()
    if compute_units.get(name):
        return compute_units[name]
    key = SCHEMA_NAMES.get(name, name)
    for candidate in (key, A + key):
        if candidate in REGISTRY:
            spec = REGISTRY.spec(candidate)
            return spec.unit if spec.kind == "float" and spec.unit else None
    if name.endswith("_small_limit"):  # step 3's limit of a gain: the gain's unit
        return unit_of(name.removesuffix("_small_limit"))
    return None


def units_of(values: Mapping[str, Any], system: str = "iwip") -> dict[str, str]:
    """``{name: unit}`` for each number in ``values`` that has a unit (a readout's values or a
    try's values and metrics); step 8's ``checks`` by :data:`CHECK_UNITS`, a ``trend``'s rows
    by their names; the figures of q1 in ``system``'s unit of q1."""
    out = _named(k for k, v in values.items() if _numeric(v))
    checks = values.get("checks")
    if isinstance(checks, Mapping):
        out.update({k: CHECK_UNITS[k] for k in checks if k in CHECK_UNITS})
    trend = values.get("trend")
    if isinstance(trend, list):
        out.update(_named(k for row in trend if isinstance(row, Mapping) for k in row if k not in out))
    unit_q1 = frame_for(system).unit
    if unit_q1 != "rad":
        q1_names = Q1_CHECKS if isinstance(checks, Mapping) else frozenset()
        out = {k: q1_unit(u, unit_q1) if k in Q1_FIGURES or k in q1_names else u for k, u in out.items()}
    return out


def _named(names: Iterable[str]) -> dict[str, str]:
    return {n: u for n in names if (u := unit_of(n)) is not None}


def _numeric(v: Any) -> bool:
    """A number, or a figure not known yet (None), or an infinity as JSON writes it."""
    return v is None or v == "inf" or (isinstance(v, int | float) and not isinstance(v, bool))
