"""The 8 steps on the TORA and the Acrobot: which apply and why, step 1's Theta(q) and Upsilon(q)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from sim_core.config.systems import systems
from sim_core.tuning.algorithm import SWEEP_NAMES, TuningStep, step, step8_met_means, steps_json, sweep_met_means
from sim_core.tuning.criteria import History
from sim_core.tuning.tries import Metrics, Readout, frame_for

IWIP = "iwip"
SYSTEM_TITLES = {"tora": "the TORA", "acrobot": "the Acrobot"}

# Lemma 1's closed forms, as the system modules (sim_core/systems/tora.py, acrobot.py) write them
FORMULAS = {
    "tora": (
        "Theta(q) = I + m e^2 - (m e cos q2)^2/(M + m)",
        "Upsilon(q, q') = -(m e cos q2/(M + m)) (k q1 - m e sin(q2) q2'^2)",
    ),
    "acrobot": (
        "Theta(q) = d - (d + (b/2) cos q2)^2/(a + b cos q2)",
        "Upsilon(q, q') = h2 - m12 h1/m11 (h: Coriolis and gravity terms)",
    ),
}

STEP4_REASON = (
    "Theta(q) is Lemma 1's function of the state, computed at every control period from the controller's "
    "model ({params}); the lab has no gain that scales it (controller.astw.Theta acts on the IWIP only), and "
    "raising it would mean a wrong model, the uncertainty whose margin docs/systems.md states. What step 4 does "
    "on the IWIP, get the system moving from its initial condition, is left to steps 5-7: their first tries "
    "start from step 3's small gains and the sweeps raise them until a try holds {q1} at 0."
)
MODEL_PARAMS = {"tora": "M, m, e, I, k", "acrobot": "m1, m2, l1, lc1, lc2, I1, I2, g"}


def skipped(system: str) -> dict[int, str]:
    """``{step: why it does not apply}`` on ``system`` (none on the IWIP)."""
    if system == IWIP:
        return {}
    reason = STEP4_REASON.format(params=MODEL_PARAMS[system], q1=frame_for(system).q1)
    return {4: f"does not apply on {SYSTEM_TITLES[system]}: {reason}"}


def applies(number: int, system: str) -> bool:
    """True if step ``number`` applies on ``system``."""
    return number not in skipped(system)


def step_for(number: int, system: str) -> TuningStep:
    """Step ``number`` as it stands on ``system``: the IWIP's :func:`step`; on the TORA and the Acrobot
    step 1 shows the model's Theta(q), Upsilon(q) (nothing to set), step 4 does not apply and steps
    5-8 read q1 in its unit (:class:`~sim_core.tuning.tries.Frame`)."""
    st = step(number)
    if system == IWIP:
        return st
    frame = frame_for(system)
    if number == 1:
        theta, ups = FORMULAS[system]
        met = f"Lemma 1's {theta} and {ups}, computed from the controller's model ({MODEL_PARAMS[system]})."
        return replace(st, unlocks=(), criterion=criterion_step1_class_one, met_means=met)
    if number == 4:
        return replace(st, unlocks=(), applies=False, skipped=skipped(system)[4])
    if number in (5, 6, 7):
        return replace(st, met_means=sweep_met_means(SWEEP_NAMES[number - 5], frame))
    if number == 8:
        return replace(st, met_means=step8_met_means(frame))
    return st


def steps_json_for(system: str) -> list[dict[str, Any]]:
    """Every step's description on ``system``, for a wizard panel (the IWIP's: :func:`steps_json`)."""
    if system == IWIP:
        return steps_json()
    return [step_for(n, system).to_json() for n in range(1, 9)]


def criterion_step1_class_one(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
    """Step 1 on the TORA and the Acrobot: Lemma 1's Theta(q) (kg m^2) and Upsilon(q, q') (N m) of the
    controller's model at the initial state; met, since the kernel computes them so at every period."""
    system = str(config["system.name"])
    plant, model = systems(config)
    q = np.array([float(config["init.theta1"]), float(config["init.theta2"])])
    qd = np.array([float(config["init.theta1_dot"]), float(config["init.theta2_dot"])])
    theta, ups = model.theta(q), model.upsilon(q, qd)
    f_theta, f_ups = FORMULAS[system]
    values = {"Theta": theta, "Upsilon": ups, "Theta_formula": f_theta, "Upsilon_formula": f_ups}
    unit_q1 = frame_for(system).unit
    text = (
        f"Lemma 1 on {SYSTEM_TITLES[system]}: {f_theta}, {f_ups}. At the initial state (q1 = {q[0]:.4g} "
        f"{unit_q1}, q2 = {q[1]:.4g} rad) Theta = {theta:.6g} kg m^2, Upsilon = {ups:.6g} N m. The kernel "
        "computes both from the controller's model at every control period (there is no key to set)."
    )
    if config["uncertainty.param"] != "none" and float(config["uncertainty.dparam"]) != 0.0:
        where = "the model's" if config["uncertainty.target"] == "model" else "the plant's"
        text += (
            f" {where} {config['uncertainty.param']} is off by {float(config['uncertainty.dparam']):g} %: "
            f"the plant's Theta there is {plant.theta(q):.6g} kg m^2."
        )
    return Readout(1, True, values, text)
