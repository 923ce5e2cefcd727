"""The paper's 8 steps as data: each :class:`TuningStep`'s instruction (verbatim), the keys it
unlocks, its criterion, and the values steps 1-3 prescribe."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sim_core.controllers.astw import SPECS as ASTW_SPECS
from sim_core.tuning.criteria import (
    Criterion,
    History,
    criterion_step1,
    criterion_step2,
    criterion_step3,
    criterion_step4,
    criterion_step8,
    lemma1_values,
    sweep_criterion,
)
from sim_core.tuning.tries import (
    IWIP_FRAME,
    K_K1_0,
    K_KM,
    K_THETA,
    K_UPSILON,
    MIN_IMPROVEMENT,
    PATIENCE,
    SMALL,
    STEP2_K1_0,
    STEP2_KM,
    TAIL,
    Frame,
    Metrics,
    Readout,
)


# ---------------------------------------------------------------- the steps
@dataclass(frozen=True)
class TuningStep:
    """One step of the algorithm: the paper's instruction and what it unlocks.

    ``unlocks``: the keys a user (or the tuner) may change at this step; ``derived``: keys
    that follow them by a stated rule (step 8 keeps (20)'s k1(0) > km: k1(0) = km + the
    margin k1(0) - km of step 2); ``needs_run``: whether the criterion reads a run; ``applies``
    False with the reason ``skipped`` for a step that does not apply on a system
    (:mod:`sim_core.tuning.class_one`).
    """

    number: int
    instruction: str
    instruction_tex: str
    unlocks: tuple[str, ...]
    criterion: Criterion
    met_means: str
    needs_run: bool
    derived: tuple[str, ...] = ()
    applies: bool = True
    skipped: str = ""

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form for a wizard panel (``applies`` and ``skipped`` only for a step that does not apply)."""
        out = {
            "number": self.number,
            "instruction": self.instruction,
            "instruction_tex": self.instruction_tex,
            "unlocks": list(self.unlocks),
            "derived": list(self.derived),
            "met_means": self.met_means,
            "needs_run": self.needs_run,
        }
        if not self.applies:
            out.update(applies=False, skipped=self.skipped)
        return out


def _schema_keys(step: int, extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    keys = [s.key for s in ASTW_SPECS if step in s.tuning_steps or s.key in extra]
    return tuple(keys)


_TEXT = (
    (
        "Compute the expressions of Θ and Υ, taking into account the invertible change of control.",
        r"Compute the expressions of  $\Theta$  and  $\Upsilon$ , taking into account the invertible change of "
        r"control.",
    ),
    (
        "Set the values of k₁ and kₘ such that k₁(0) > 1 and kₘ = 1.",
        r"Set the values of  $k_1$  and  $k_m$  such that  $k_1(0) > 1$  and  $k_m = 1$ .",
    ),
    (
        "Initialization of ω₁, γ₁, ε and η with small values.",
        r"Initialization of  $\omega_1$ ,  $\gamma_1$ ,  $\varepsilon$  and  $\eta$  with small values.",
    ),
    (
        "Increase the value of Θ(q) until the pendulum is able to move from the initial condition.",
        r"Increase the value of  $\Theta(q)$  until the pendulum is able to move from the initial condition.",
    ),
    (
        "For fixed values of γ₁, ε and η, increase ω₁.",
        r"For fixed values of  $\gamma_1$ ,  $\varepsilon$  and  $\eta$ , increase  $\omega_1$ .",
    ),
    (
        "For fixed values of ω₁, ε and η, increase γ₁.",
        r"For fixed values of  $\omega_1$ ,  $\varepsilon$  and  $\eta$ , increase  $\gamma_1$ .",
    ),
    (
        "Set the values of ω₁ and γ₁ and increase the value of ε and η.",
        r"Set the values of  $\omega_1$  and  $\gamma_1$  and increase the value of  $\varepsilon$  and  $\eta$ .",
    ),
    (
        "Increase the value of kₘ until obtaining a satisfactory behavior.",
        r"Increase the value of  $k_m$  until obtaining a satisfactory behavior.",  # the extracted text garbles k_m
    ),
)


def sweep_met_means(names: str, frame: Frame = IWIP_FRAME) -> str:
    """What "met" means at steps 5-7 (raising ``names``), on ``frame``'s q1 and unit."""
    return (
        f"Raising {names} no longer pays. A raise pays if it lowers J = ISE/ISE_f + IAE/IAE_f + T_c/T_c,f "
        f"(T_c: settling plus recovery time in a {frame.settle_band:g} {frame.unit} band; f: the step's first try) "
        f"by {100 * MIN_IMPROVEMENT:g} % below the kept try's (the first admissible try, then each raise that "
        "paid). Met when a raise is not admissible (diverged, "
        f"|{frame.q1}| >= {frame.balanced:g} {frame.unit} over the last {TAIL:g} s, over step 8's chattering or "
        "saturation limit) after an admissible try, when a raise does not pay after one has paid, or after "
        f"{PATIENCE} raises in a row that do not pay before any has. The kept try's values are kept."
    )


def step8_met_means(frame: Frame = IWIP_FRAME) -> str:
    """What "met" means at step 8, on ``frame``'s q1 and unit."""
    q, u = frame.q1, frame.unit
    return (
        f"Satisfactory: not diverged, |{q}| < {frame.balanced:g} {u} over the last 3 s, settling time <= 5 s and "
        f"recovery after the push <= 3 s (in a {frame.settle_band:g} {u} band), ISE <= {q}(0)^2 t_ref/2 and "
        f"IAE <= |{q}(0)| t_ref (t_ref = 2 s), chattering <= 50 N m/s, saturated <= 1 % of the time."
    )


SWEEP_NAMES = ("omega1", "gamma1", "eps and eta")  # what steps 5, 6 and 7 raise

_MET = (
    "The controller's Theta and Upsilon equal Lemma 1's Theta = i2 I/(I + i2) and "
    "Upsilon = i2 m0 g sin(theta1)/(I + i2), computed from the plant.",
    "k1(0) > 1 and km = 1.",
    "0 < omega1 <= 1 s^-3, 0 < gamma1 <= 1, 0 < eps <= 1e-3 s^-1, 0 < eta <= 1e-3 s^-3.",
    "The pendulum moves from its initial condition to the upright and stays there: before any push, |theta1| "
    "reaches half of |theta1(0)| and never exceeds twice |theta1(0)|.",
    *(sweep_met_means(names) for names in SWEEP_NAMES),
    step8_met_means(),
)

_CRITERIA: tuple[Criterion, ...] = (
    criterion_step1,
    criterion_step2,
    criterion_step3,
    criterion_step4,
    sweep_criterion(5, _schema_keys(5)),
    sweep_criterion(6, _schema_keys(6)),
    sweep_criterion(7, _schema_keys(7)),
    criterion_step8,
)

STEPS: tuple[TuningStep, ...] = tuple(
    TuningStep(
        number=n,
        instruction=_TEXT[n - 1][0],
        instruction_tex=_TEXT[n - 1][1],
        unlocks=_schema_keys(n, {1: (K_THETA, K_UPSILON), 4: (K_THETA,)}.get(n, ())),
        criterion=_CRITERIA[n - 1],
        met_means=_MET[n - 1],
        needs_run=n >= 4,
        derived=(K_K1_0,) if n == 8 else (),
    )
    for n in range(1, 9)
)
TUNED_KEYS: tuple[str, ...] = tuple(dict.fromkeys(k for s in STEPS for k in (*s.unlocks, *s.derived)))


def step(number: int) -> TuningStep:
    """The step ``number`` (1-8)."""
    if not 1 <= number <= len(STEPS):
        raise ValueError(f"step must be 1-{len(STEPS)}, got {number}")
    return STEPS[number - 1]


def steps_json() -> list[dict[str, Any]]:
    """Every step's description, for a wizard panel."""
    return [s.to_json() for s in STEPS]


def judge(number: int, config: Mapping[str, Any], m: Metrics | None, history: History = ()) -> Readout:
    """Step ``number``'s readout for a run of ``config`` with metrics ``m`` (None for steps
    1-3, which read the configuration only) after the tries ``history``."""
    return step(number).criterion(config, m, history)


def prescribed_values(number: int, config: Mapping[str, Any]) -> dict[str, Any]:
    """The values steps 1-3 prescribe (step 1: Lemma 1's, on the IWIP; 2: k1(0) = 2, km = 1; 3: the
    :data:`SMALL` values); empty for the steps that are searched."""
    if number == 1:
        if config.get("system.name", "iwip") != "iwip":
            return {}  # the TORA's and the Acrobot's Theta(q), Upsilon(q) are the model's: nothing to set
        v = lemma1_values(config)
        return {K_THETA: v["Theta"], K_UPSILON: v["Upsilon"]}
    if number == 2:
        return {K_K1_0: STEP2_K1_0, K_KM: STEP2_KM}
    if number == 3:
        return dict(SMALL)
    return {}


def k1_0_for_km(km: float, chosen_step2: Mapping[str, Any]) -> float:
    """Step 8's derived k1(0): km plus step 2's margin k1(0) - km, so k1(0) > km holds."""
    margin = float(chosen_step2.get(K_K1_0, STEP2_K1_0)) - float(chosen_step2.get(K_KM, STEP2_KM))
    return km + max(margin, 0.0)
