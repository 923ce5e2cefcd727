"""Scenario 2's family of plants with Remark 7's Theta at 200 %, set against the margin dI < alpha1."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from iwip_lab.studies.claim_criteria import reaching_time
from iwip_lab.studies.claims_simulations import s2_200_verdict
from iwip_lab.studies.sweep import RunOutcome
from sim_core.analysis.report import analyse
from sim_core.config.scenario import scenario_overrides
from sim_core.config.values import resolve
from sim_core.model.plant import physical_plant

FAMILY_I = (0.010, 0.015, 0.021, 0.024, 0.030, 0.040, 0.050)
"""The family's pendulum inertias I (kg m^2)."""
FAMILY_READING = "remark7-plant"
"""The reading whose plant gives the family its Theta (Remark 7's 0.0092 kg m^2) and m0."""


def family_plants(preset: str = "sim-s2") -> list[tuple[str, dict[str, Any]]]:
    """Per I of :data:`FAMILY_I`: a label and the direct plant values (I, i2 in kg m^2, m0 in kg m) of a
    plant with the Theta = i2 I / (I + i2) and m0 of :data:`FAMILY_READING`'s: i2 = Theta I / (I - Theta)."""
    base = physical_plant(resolve(scenario_overrides(preset, reading=FAMILY_READING)))
    theta = base.Theta
    out = []
    for inertia in FAMILY_I:
        i2 = theta * inertia / (inertia - theta)
        out.append((f"I = {inertia:g} kg m^2", {"plant.I": inertia, "plant.i2": i2, "plant.m0": base.m0}))
    return out


@dataclass(frozen=True)
class FamilyRow:
    """One plant of the family at 200 %: the margin's prediction and the run's verdict(s)."""

    I: float  # kg m^2, the configured (model's) I
    i2: float  # kg m^2
    theta: float  # kg m^2, Theta = i2 I / (I + i2)
    dI: float  # kg m^2, I_true - I_model
    dI_max: float | None  # kg m^2, the margin (alpha1 for the sliding-mode laws)
    inside: bool  # dI < dI_max: the zero dynamics on sigma = 0 are stable
    verdict: str  # claim 5's verdict on this run
    verdict_long: str | None  # and on the run twice as long
    tail_max_abs_theta1: float  # rad, over the last 2 s of the (first) run
    peak_k1: float
    reaching: float  # s, reaching time of the (first) run; inf: never
    reaching_long: float | None  # s, of the long run


def family_rows(runs: list[RunOutcome], long: list[RunOutcome]) -> list[FamilyRow]:
    """The family's rows in I order; ``long``: the same plants run twice as long (may be empty)."""
    by_i = {float(o.config["plant.I"]): o for o in long}
    rows = []
    for o in sorted(runs, key=lambda x: float(x.config["plant.I"])):
        a = analyse(o.config)
        mg = a.margin
        plant = physical_plant(dict(o.config))
        lo = by_i.get(plant.I)
        rows.append(
            FamilyRow(
                I=plant.I,
                i2=plant.i2,
                theta=plant.Theta,
                dI=mg.dI if mg is not None else math.nan,
                dI_max=mg.dI_max if mg is not None else None,
                inside=bool(mg is not None and mg.stable),
                verdict=s2_200_verdict(o),
                verdict_long=s2_200_verdict(lo) if lo is not None else None,
                tail_max_abs_theta1=o.tail_max_abs_theta1,
                peak_k1=float(o.metrics["peak_k1"]) if o.metrics["peak_k1"] is not None else math.nan,
                reaching=reaching_time(o),
                reaching_long=reaching_time(lo) if lo is not None else None,
            )
        )
    return rows


def margin_summary(rows: list[FamilyRow]) -> str:
    """What the family says of the margin, at the run's length and (when run) at twice it."""
    inside = [r for r in rows if r.inside]
    outside_hold = [r for r in rows if not r.inside and r.verdict == "reproduced"]
    fails = [r for r in inside if r.verdict != "reproduced"]
    text = f"Inside the margin: {len(inside)} plants, claim 5 holds on {len(inside) - len(fails)}"
    text += f"; outside: {len(rows) - len(inside)}, holds on {len(outside_hold)}. "
    if not fails:
        return text + "Every plant inside the margin holds on this family."
    names = ", ".join(f"{r.I:g}" for r in fails)
    text += (
        f"At the run's length the margin is necessary, not sufficient: inside it claim 5 fails for I = {names} kg m^2"
    )
    if any(r.verdict_long is None for r in fails):
        return text + "."
    late = [r for r in fails if r.verdict_long == "reproduced"]
    if len(late) == len(fails):
        when = ", ".join(f"{r.reaching_long:.3g} s" for r in late if r.reaching_long is not None)
        return text + (
            f", and holds there given twice the run's length (reaching at {when}): the failure is the finite "
            "horizon (reaching outlasts the run), not the margin."
        )
    return text + f"; given twice the run's length it still fails for {len(fails) - len(late)} of them."
