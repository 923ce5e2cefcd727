"""The automatic tuner: the paper's 8-step algorithm carried out on headless runs.

Every try is a full run of the preset's scenario (its duration, push, sensors, actuator)
with the same noise seeds ``seed, seed + 1, ...`` (one per ``Budget.seeds``), judged by the
step's criterion of :mod:`sim_core.tuning.steps` on the seeds' median metrics. Step by step
(``r`` = ``Budget.ratio``, each tried value rounded to 4 significant digits):

1. Theta and Upsilon := Lemma 1's values computed from the plant (met by construction);
2. k1(0) := 2, km := 1;
3. omega1 := 1, gamma1 := 1, eps := 1e-3, eta := 1e-3 (the "small" values);
4. Theta := Theta_1 r^k, k = 0, 1, ... until the pendulum moves from its initial
   condition to the upright and stays up (before the push, |theta1| reaches half of
   |theta1(0)| and never exceeds twice it); that Theta is kept. If none does within the
   budget, tuning stops there;
5. omega1 := omega1_3 r^k, k = 0, 1, ... until raising no longer pays (see
   :mod:`sim_core.tuning.steps`: J = ISE/ISE_f + IAE/IAE_f + T_c/T_c,f must fall by 5 % per
   raise; a raise that diverges, leaves |theta1| >= 0.05 rad over the last 3 s, chatters
   over 50 N m/s or saturates over 1 % of the time stops the sweep; so do 8 raises in a
   row that change nothing); the kept try's value is kept;
6. the same for gamma1;  7. the same for eps, then for eta;
8. km := km_2 r^k with k1(0) = km + 1 (so that (20)'s k1(0) > km holds) until the
   behaviour is satisfactory (:class:`sim_core.tuning.steps.Satisfactory`); the first
   satisfactory km is kept. If none is, the try failing the fewest criteria is kept
   (lowest ISE + IAE among those) and the step is reported not met.

On the TORA and the Acrobot step 1 keeps nothing (Theta(q), Upsilon(q) are the model's) and step 4
does not apply: its report says why (:mod:`sim_core.tuning.class_one`) and steps 5-7 start from step 3.

The budgets: ``quick`` (3 seeds per try, for tests and a first look) and ``full`` (9
seeds: a raise's 5 % must stand out of the seed-to-seed spread of J, about 2 % with 9
seeds and 6 % with 5 on the testbed model). Each try is a few milliseconds per seed.
alpha1 and mu are not part of the algorithm: they keep the preset's values. The same
seed gives the same tries, the same preset and the same report, byte for byte.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from sim_core.config.presets import load_preset
from sim_core.config.readings import BASELINE_READING
from sim_core.config.values import resolve, validate
from sim_core.engine.simulation import Simulation
from sim_core.tuning import steps as T
from sim_core.tuning.class_one import step_for
from sim_core.tuning.tries import Trials
from sim_core.tuning.tune_report import COMPARED, compare_gains, comparison_summary, label_of, markdown

REPORT_VERSION = 1


@dataclass(frozen=True)
class Budget:
    """How hard the tuner works: seeds per try, geometric ratio, tries per sweep and the
    number of held-out seeds of the final comparison."""

    name: str
    seeds: int
    ratio: float
    max_tries: int
    compare_seeds: int


BUDGETS = {
    "quick": Budget("quick", seeds=3, ratio=2.0, max_tries=12, compare_seeds=5),
    "full": Budget("full", seeds=9, ratio=2.0, max_tries=16, compare_seeds=10),
}
COMPARE_SEED_OFFSET = 1000  # the comparison's seeds: seed + 1000 + i, never used by the tries


@dataclass(frozen=True)
class Progress:
    """A progress report: the step (1-8), tries so far, the try just judged, a fraction
    of the work done (0-1, by steps) and a one-line message."""

    step: int
    tries: int
    label: str
    fraction: float
    message: str


class TuneCancelledError(Exception):
    """``cancelled()`` returned True: the tuner stopped between two tries."""


@dataclass
class StepReport:
    """What one step tried, measured and kept."""

    number: int
    met: bool
    kept: dict[str, Any]
    note: str
    tries: list[T.TryRecord] = field(default_factory=list)
    system: str = "iwip"
    applies: bool = True

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form (``applies`` and ``skipped`` only for a step that does not apply)."""
        st = step_for(self.number, self.system)
        out = {
            "number": self.number,
            "instruction": st.instruction,
            "met_means": st.met_means,
            "unlocks": list(st.unlocks),
            "met": self.met,
            "kept": T.jsonable(self.kept),
            "note": self.note,
            "tries": [_without_trend(t.to_json()) for t in self.tries],
        }
        if not self.applies:
            out.update(applies=False, skipped=st.skipped)
        return out


def _without_trend(d: dict[str, Any]) -> dict[str, Any]:
    """A try's JSON without its readout's ``trend`` (the report lists every try already)."""
    ro = d.get("readout")
    if ro is not None and "trend" in ro["values"]:
        d["readout"] = {**ro, "values": {k: v for k, v in ro["values"].items() if k != "trend"}}
    return d


@dataclass
class TuneResult:
    """The tuner's output: the wizard state it filled, each step's report, the tuned
    configuration's overrides and the comparison with the preset's own gains."""

    preset: str
    seed: int
    budget: Budget
    state: T.WizardState
    steps: list[StepReport]
    completed: bool
    comparison: dict[str, Any] | None = None

    @property
    def satisfactory(self) -> bool:
        """True if the tuner reached step 8 and met it (satisfactory behaviour)."""
        return self.completed and self.steps[-1].number == 8 and self.steps[-1].met

    @property
    def all_met(self) -> bool:
        """True if every step's criterion was met."""
        return self.completed and all(s.met for s in self.steps if s.applies)

    @property
    def tuned(self) -> dict[str, Any]:
        """The tuned keys and their values."""
        return {k: v for n in sorted(self.state.chosen) for k, v in self.state.chosen[n].items()}

    def preset_toml(self) -> str:
        """The tuned preset (self-contained; a source for every key)."""
        run = f"iwip-lab tune --preset {self.preset} --seed {self.seed} --budget {self.budget.name}"
        sources = {}
        for n in sorted(self.state.chosen):
            for key in self.state.chosen[n]:
                how = step_for(n, self.state.system).instruction
                if key in step_for(n, self.state.system).derived:
                    how = "derived: k1(0) = km + step 2's margin k1(0) - km, so that (20)'s k1(0) > km holds"
                sources[key] = f"tuned by the 8-step wizard, step {n} ({how}); {run}"
        kept = self.tuned
        title = f"{load_preset(self.preset).title}, tuned by the 8-step algorithm"
        desc = (
            f"Preset {self.preset} with the ASTW gains found by the automatic 8-step tuner "
            f"(seed {self.seed}, budget {self.budget.name})."
        )
        return T.preset_toml(title, desc, self.state.base, self.state.sources, kept, sources)

    def to_json(self) -> dict[str, Any]:
        """The report as JSON-ready data."""
        return {
            "version": REPORT_VERSION,
            "preset": self.preset,
            "seed": self.seed,
            "budget": {
                "name": self.budget.name,
                "seeds": self.budget.seeds,
                "ratio": self.budget.ratio,
                "max_tries": self.budget.max_tries,
                "compare_seeds": self.budget.compare_seeds,
            },
            "completed": self.completed,
            "satisfactory": self.satisfactory,
            "all_steps_met": self.all_met,
            "tuned": T.jsonable(self.tuned),
            "preset_values": T.jsonable({k: self.state.base.get(k) for k in self.tuned}),
            "steps": [s.to_json() for s in self.steps],
            "comparison": T.jsonable(self.comparison),
        }

    def report_json(self) -> str:
        """:meth:`to_json` as an indented JSON string."""
        return json.dumps(self.to_json(), indent=2) + "\n"

    def report_markdown(self) -> str:
        """The report as Markdown."""
        return markdown(self)


# ---------------------------------------------------------------- running tries
def _sig(v: float, digits: int = 4) -> float:
    return float(f"{v:.{digits}g}")


class _Trials:
    """Runs a configuration on the tuner's seeds and aggregates the metrics."""

    def __init__(self, seeds: Sequence[int]) -> None:
        self.seeds = tuple(seeds)
        self.count = 0

    def metrics(self, config: Mapping[str, Any]) -> dict[str, Any]:
        runs = [run_with_seed(config, s) for s in self.seeds]
        self.count += 1
        return T.aggregate(runs)


def run_with_seed(config: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """:func:`sim_core.tuning.steps.run_metrics` of one run of ``config`` with ``sim.seed`` = ``seed``."""
    sim = Simulation({**config, "sim.seed": seed})
    sim.run()
    return T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged)


# ---------------------------------------------------------------- the tuner
def start_state(
    preset: str,
    reading: str | None = BASELINE_READING,
    overrides: Mapping[str, Any] | None = None,
    override_sources: Mapping[str, str] | None = None,
) -> T.WizardState:
    """The walk the tuner starts from: :meth:`WizardState.for_preset`'s scenario (the ASTW on
    ``preset`` under ``reading``) with ``overrides`` on top, each cited by ``override_sources``
    (else "set for this tuning run"); raises ConfigError for a configuration that cannot run."""
    state = T.WizardState.for_preset(preset, reading)
    for key, value in (overrides or {}).items():
        state.base[key] = validate(key, value)
        state.sources[key] = (override_sources or {}).get(key, "set for this tuning run (overrides on the preset)")
    resolve(state.base)
    return state


def autotune(
    preset: str,
    seed: int = 0,
    budget: str | Budget = "full",
    progress: Callable[[Progress], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    compare: bool = True,
    overrides: Mapping[str, Any] | None = None,
    override_sources: Mapping[str, str] | None = None,
    reading: str | None = BASELINE_READING,
) -> TuneResult:
    """Carry out the 8 steps on preset ``preset`` under ``reading`` (default: the preset as it
    is; None: the default reading), starting from :meth:`WizardState.for_preset`'s scenario,
    with ``overrides`` (e.g. a live session's push force) on top.

    ``progress`` is called after every try; ``cancelled`` is polled before every try
    (True raises :class:`TuneCancelledError`). ``compare`` runs the tuned gains and the
    preset's own gains on held-out seeds (``seed + 1000 + i``) and stores the medians.
    ``override_sources`` cite where an override comes from (a reading's sources).
    """
    b = BUDGETS[budget] if isinstance(budget, str) else budget
    state = start_state(preset, reading, overrides, override_sources)
    walk = Walk(state, b, _Trials([seed + i for i in range(b.seeds)]), progress, cancelled)
    reports = walk.prescribed()
    step4 = walk.step4()
    reports.append(step4)
    if not step4.met and step4.applies:
        return TuneResult(preset, seed, b, state, _on(state, reports), completed=False)
    for number, keys in ((5, (T.K_OMEGA1,)), (6, (T.K_GAMMA1,)), (7, (T.K_EPS, T.K_ETA))):
        reports.append(walk.sweep(number, keys))
    reports.append(walk.step8())
    result = TuneResult(preset, seed, b, state, _on(state, reports), completed=True)
    if compare:
        result.comparison = compare_gains(
            state.base, result.tuned, [seed + COMPARE_SEED_OFFSET + i for i in range(b.compare_seeds)]
        )
    if progress is not None:
        progress(Progress(8, walk.trials.count, "done", 1.0, "done"))
    return result


class Walk:
    """One walk through the steps that runs its own tries: the wizard's state, the budget, the trials
    (headless runs on the tuner's seeds, or a live session's: ``server/api/wizard_trials.py``)."""

    def __init__(
        self,
        state: T.WizardState,
        budget: Budget,
        trials: Trials,
        progress: Callable[[Progress], None] | None,
        cancelled: Callable[[], bool] | None,
    ) -> None:
        self.state, self.b, self.trials = state, budget, trials
        self.progress, self.cancelled = progress, cancelled

    def run_try(self, number: int, overrides: Mapping[str, Any], label: str, sub: float = 0.0) -> T.TryRecord:
        """Run and record one try at step ``number`` (``sub``: the share of the step done, 0-1)."""
        if self.cancelled is not None and self.cancelled():
            raise TuneCancelledError(f"cancelled at step {number}")
        cfg = self.state.config(upto=number)  # the step's own start: the values kept up to it
        cfg.update(overrides)
        cfg = resolve(cfg)
        rec = self.state.record(cfg, self.trials.metrics(cfg), label)
        if self.progress is not None:
            verdict = "met" if rec.readout and rec.readout.met else "not met"
            frac = min((number - 1 + min(sub, 0.99)) / len(T.STEPS), 1.0)
            self.progress(Progress(number, self.trials.count, label, frac, f"step {number}/8: {label}: {verdict}"))
        return rec

    def step_tries(self, number: int) -> list[T.TryRecord]:
        """Every try recorded at step ``number``, in order."""
        return [h for h in self.state.history if h.step == number]

    def prescribed(self) -> list[StepReport]:
        """Steps 1-3: the prescribed values, each kept and judged once."""
        reports = []
        for number in (1, 2, 3):
            self.state.current = number
            values = T.prescribed_values(number, self.state.config())
            self.state.choose(values, number)
            rec = self.run_try(number, {}, label_of(values) or "the model's Theta(q), Upsilon(q)")
            met, text = bool(rec.readout and rec.readout.met), rec.readout.explanation if rec.readout else ""
            reports.append(StepReport(number, met, values, text, [rec]))
        return reports

    def step4(self) -> StepReport:
        """Step 4: raise Theta until the pendulum moves from its initial condition."""
        b, state = self.b, self.state
        state.current = 4
        if 4 in state.skipped():  # the TORA's and the Acrobot's Theta(q) is the model's (class_one.py)
            return StepReport(4, False, {}, state.skipped()[4], [], state.system, applies=False)
        theta_1 = float(state.chosen.get(1, {}).get(T.K_THETA) or T.lemma1_values(state.config(3))["Theta"])
        for k in range(b.max_tries):
            theta = _sig(theta_1 * b.ratio**k)
            rec = self.run_try(4, {T.K_THETA: theta}, f"Theta = {theta:.4g}", k / b.max_tries)
            if rec.readout and rec.readout.met:
                state.choose({T.K_THETA: theta}, 4)
                tries4 = self.step_tries(4)
                return StepReport(4, True, dict(state.chosen[4]), _last_text(tries4), tries4)
        tries4 = self.step_tries(4)
        note = f"No Theta up to {tries4[-1].values[T.K_THETA]:.4g} moved the pendulum: tuning stopped."
        return StepReport(4, False, {}, note, tries4)

    def sweep(self, number: int, keys: tuple[str, ...]) -> StepReport:
        """Steps 5-7: raise each of ``keys`` in turn until raising it no longer pays."""
        self.state.current = number
        stopped: list[bool] = []
        notes: list[str] = []
        for i, key in enumerate(keys):
            met_key, note = self._sweep_key(number, key, i, len(keys))
            stopped.append(met_key)
            notes += [note] if note else []
        tries = self.step_tries(number)
        kept = {k: self.state.config()[k] for k in keys}
        return StepReport(number, all(stopped), kept, " ".join([*notes, _sweep_note(tries, kept)]), tries)

    def _sweep_key(self, number: int, key: str, i: int, n_keys: int) -> tuple[bool, str]:
        """One key's sweep (the ``i``-th of the step's ``n_keys``): (stopped, a note if the budget ran out)."""
        b = self.b
        start = float(self.state.config(upto=number)[key])
        first_k = 0 if i == 0 else 1  # a later sub-sweep starts from the kept, measured value
        met_key = False
        for k in range(first_k, b.max_tries):
            value = _sig(start * b.ratio**k)
            label = f"{key.removeprefix(T.A)} = {value:.4g}"
            rec = self.run_try(number, {key: value}, label, (i + k / b.max_tries) / n_keys)
            if rec.readout and rec.readout.met:
                met_key = True
                break
        kept_try = T.sweep_kept(self.step_tries(number))
        if kept_try is not None:
            self.state.choose({key: kept_try.record.values[key]}, number)
        if met_key:
            return True, ""
        # the budget ran out before the criterion stopped the sweep
        if kept_try is None:
            why = "no try was admissible; the value before the step stays"
        elif kept_try.record is self.step_tries(number)[-1] and kept_try.raised:
            why = "the last raise still paid"
        else:
            met_key, why = True, "the later raises did not pay; the kept value stays"
        return met_key, f"{key.removeprefix(T.A)}: no stop within {b.max_tries} tries: {why}."

    def step8(self) -> StepReport:
        """Step 8: raise km (k1(0) following) until the behaviour is satisfactory."""
        b, state = self.b, self.state
        state.current = 8
        km_2 = float(state.chosen.get(2, {}).get(T.K_KM) or state.config(7)[T.K_KM])
        chosen8: dict[str, Any] | None = None
        for k in range(b.max_tries):
            km = _sig(km_2 * b.ratio**k)
            values = {T.K_KM: km, T.K_K1_0: _sig(T.k1_0_for_km(km, state.chosen.get(2, {})))}
            rec = self.run_try(8, values, f"km = {km:.4g}", k / b.max_tries)
            if rec.readout and rec.readout.met:
                chosen8 = values
                break
        tries8 = self.step_tries(8)
        met8 = chosen8 is not None
        if chosen8 is None:
            fallback = min(tries8, key=_step8_rank)
            chosen8 = {T.K_KM: fallback.values[T.K_KM], T.K_K1_0: fallback.values[T.K_K1_0]}
        state.choose(chosen8, 8)
        note = (
            _last_text(tries8)
            if met8
            else f"No km up to {tries8[-1].values[T.K_KM]:.4g} was satisfactory; kept the try failing the fewest "
            "criteria."
        )
        return StepReport(8, met8, dict(chosen8), note, tries8)


def _on(state: T.WizardState, reports: list[StepReport]) -> list[StepReport]:
    """``reports`` marked with the walk's system (their JSON states the steps as they stand on it)."""
    for r in reports:
        r.system = state.system
    return reports


def _last_text(tries: Sequence[T.TryRecord]) -> str:
    ro = tries[-1].readout if tries else None
    return ro.explanation if ro else ""


def _sweep_note(tries: Sequence[T.TryRecord], kept: Mapping[str, Any]) -> str:
    texts = [t.readout.explanation for t in tries if t.readout and t.readout.met]
    return " ".join(texts) if texts else f"No stop reached within the budget; kept {label_of(kept)}."


def _step8_rank(t: T.TryRecord) -> tuple[int, float]:
    m = t.metrics or {}
    checks = T.SATISFACTORY.check(m)
    failed = sum(1 for c in checks.values() if not c["ok"])
    return failed, float(m.get("ise", math.inf)) + float(m.get("iae", math.inf))


__all__ = ["COMPARED", "compare_gains", "comparison_summary"]  # (the report, sim_core.tuning.tune_report)
