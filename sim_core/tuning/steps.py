"""The paper's 8-step tuning algorithm for the ASTW (section "Parameters tuning"), as data.

Each :class:`TuningStep` carries its number, the paper's instruction verbatim, the
``controller.astw.*`` keys it unlocks (from the schema's ``tuning_steps``) and a criterion
that turns a run's metrics and configuration into a :class:`Readout` ``{met, values,
explanation}``. :class:`WizardState` is what a browser wizard walks through (current step,
values kept at each step, every try with its metrics) and serialises to JSON so a server
can persist it; :func:`preset_toml` exports the kept values as a preset that
:func:`sim_core.config.presets.load_preset` reads. The automatic tuner (``sim_core.tuning.autotune``)
drives the same steps and criteria on headless runs.

What "met" means, step by step (the thresholds are module constants or
:class:`Satisfactory` fields):

1. the controller's Theta and Upsilon are Lemma 1's, computed from the plant:
   Theta = i2 I/(I + i2) (kg m^2), Upsilon = i2 m0 g sin(theta1)/(I + i2) (N m);
2. k1(0) > 1 and km = 1;
3. omega1 <= 1 s^-3, gamma1 <= 1, eps <= 1e-3 s^-1 and eta <= 1e-3 s^-3, all > 0;
4. the controller moves the pendulum from its initial condition to the upright and holds
   it there: before any push, |theta1| falls to half of |theta1(0)| and never exceeds
   twice |theta1(0)| (a pendulum that is lifted and then falls over has not "moved from
   the initial condition" in a usable way);
5.-7. raising the parameter no longer pays. With the cost J = ISE/ISE_f + IAE/IAE_f +
   T_c/T_c,f (T_c: convergence time, settling plus recovery after the push, in the
   ``SETTLE_BAND`` of 0.02 rad; f: the step's first try), a raise "pays" if it lowers J
   by at least ``MIN_IMPROVEMENT`` below the kept try's (the first admissible try, then
   each raise that paid). Met once an admissible try is kept and a raise is not
   admissible (diverged, not balanced at the end, over step 8's chattering or saturation
   limit); or once a raise has paid and the next one does not; or after ``PATIENCE``
   raises in a row that do not pay before any has (the parameter does not matter);
8. the behaviour is satisfactory by every :class:`Satisfactory` criterion.

On the TORA and the Acrobot (:mod:`sim_core.tuning.class_one`) step 1 reads the model's Theta(q)
and Upsilon(q), step 4 does not apply (the walk passes over it, saying why), and the criteria
read q1 in its own unit with a 1e-3 settling band (:class:`~sim_core.tuning.tries.Frame`).

This module is the algorithm's one namespace: it re-exports the public names of
:mod:`~sim_core.tuning.tries` (keys, thresholds, a try's metrics and record),
:mod:`~sim_core.tuning.criteria` (what "met" means), :mod:`~sim_core.tuning.algorithm`
(the steps as data), :mod:`~sim_core.tuning.units` (the unit of each figure a readout or a try
reports) and :mod:`~sim_core.tuning.wizard` (the wizard's state, the preset export).
"""

from __future__ import annotations

from sim_core.tuning.algorithm import (
    STEPS,
    TUNED_KEYS,
    TuningStep,
    judge,
    k1_0_for_km,
    prescribed_values,
    step,
    steps_json,
)
from sim_core.tuning.criteria import (
    REVISIT_AFTER,
    SATISFACTORY,
    STEP4_REVISIT_AFTER,
    Criterion,
    History,
    Kept,
    Satisfactory,
    admissible,
    cost,
    criterion_step1,
    criterion_step2,
    criterion_step3,
    criterion_step4,
    criterion_step8,
    lemma1_values,
    sweep_criterion,
    sweep_kept,
)
from sim_core.tuning.tries import (
    BALANCED,
    IWIP_FRAME,
    K_EPS,
    K_ETA,
    K_GAMMA1,
    K_K1_0,
    K_KM,
    K_OMEGA1,
    K_THETA,
    K_UPSILON,
    MIN_IMPROVEMENT,
    PATIENCE,
    SETTLE_BAND,
    SMALL,
    STEP2_K1_0,
    STEP2_KM,
    TAIL,
    A,
    Frame,
    Metrics,
    Readout,
    TryRecord,
    aggregate,
    frame_for,
    frame_of,
    jsonable,
    run_metrics,
)
from sim_core.tuning.units import units_of
from sim_core.tuning.wizard import (
    WIZARD_VERSION,
    WizardState,
    preset_toml,
)

__all__ = [
    "BALANCED",
    "IWIP_FRAME",
    "K_EPS",
    "K_ETA",
    "K_GAMMA1",
    "K_K1_0",
    "K_KM",
    "K_OMEGA1",
    "K_THETA",
    "K_UPSILON",
    "MIN_IMPROVEMENT",
    "PATIENCE",
    "REVISIT_AFTER",
    "SATISFACTORY",
    "SETTLE_BAND",
    "SMALL",
    "STEP2_K1_0",
    "STEP2_KM",
    "STEP4_REVISIT_AFTER",
    "STEPS",
    "TAIL",
    "TUNED_KEYS",
    "WIZARD_VERSION",
    "A",
    "Criterion",
    "Frame",
    "History",
    "Kept",
    "Metrics",
    "Readout",
    "Satisfactory",
    "TryRecord",
    "TuningStep",
    "WizardState",
    "admissible",
    "aggregate",
    "cost",
    "criterion_step1",
    "criterion_step2",
    "criterion_step3",
    "criterion_step4",
    "criterion_step8",
    "frame_for",
    "frame_of",
    "jsonable",
    "judge",
    "k1_0_for_km",
    "lemma1_values",
    "prescribed_values",
    "preset_toml",
    "run_metrics",
    "step",
    "steps_json",
    "sweep_criterion",
    "sweep_kept",
    "units_of",
]
