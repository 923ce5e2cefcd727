"""Issue 27, Remark 1: the 8-step wizard and the tuner on the TORA and the Acrobot.

The wizard walks the steps that apply (step 4 does not: Theta(q) is the model's, with its reason)
from the presets' values, judging q1 in its own unit (the TORA's cart in m); the tuner runs there and
its gains are rerun headless and compared with the preset's by ISE."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pytest

from sim_core import Simulation
from sim_core.config.presets import load_preset
from sim_core.engine import layout as Lo
from sim_core.systems import get_system
from sim_core.tuning import autotune as AT
from sim_core.tuning import steps as T

PRESETS = {"tora": "tora-rtac", "acrobot": "acrobot-spong"}
Q1_UNIT = {"tora": "m", "acrobot": "rad"}  # docs/systems.md: the TORA's q1 is the cart's x in m
BAND = 1e-3  # q1's unit: the Remark 1 claims' "converged" |q1| (docs/systems.md)


def _lemma1(system: str, q: np.ndarray) -> float:
    """Theta = m22 - m21 m12/m11 from the module's inertia matrix M(q), kg m^2 (Lemma 1's definition)."""
    m = get_system(system).inertia(q)
    return float(m[1, 1] - m[1, 0] * m[0, 1] / m[0, 0])


def _settled_at(log: np.ndarray, band: float) -> float:
    """s from the start until |q1| stays below ``band`` for good, read off the log directly."""
    out = np.nonzero(np.abs(log[:, Lo.L_TH1]) >= band)[0]
    return 0.0 if out.size == 0 else float(log[out[-1] + 1, Lo.L_T] - log[0, Lo.L_T])


@pytest.mark.parametrize("system", sorted(PRESETS))
def test_the_wizard_walks_the_steps_that_apply_and_says_why_step_4_does_not(system: str) -> None:
    state = T.WizardState.for_preset(PRESETS[system])
    assert state.system == system
    reason = state.skipped()[4]
    assert reason.startswith(f"does not apply on the {'TORA' if system == 'tora' else 'Acrobot'}: Theta(q)")
    # step 1: Lemma 1's Theta at the initial state, from the controller's model; nothing to set
    assert state.step.unlocks == ()
    rec = state.evaluate(state.config())
    assert rec.readout is not None and rec.readout.met
    q0 = np.array([float(load_preset(PRESETS[system]).overrides["init.q1"]), 0.0])
    assert rec.readout.values["Theta"] == pytest.approx(_lemma1(system, q0), rel=1e-12)
    visited = [state.current]
    for _ in range(2):  # steps 2 and 3: the paper's prescribed values
        state.next()
        visited.append(state.current)
        state.choose(T.prescribed_values(state.current, state.config()))
        rec = state.evaluate(state.config())
        assert rec.readout is not None and rec.readout.met, rec.readout
    walk = AT.Walk(state, AT.Budget("t", 1, 2.0, 12, 1), _HeadlessTrials(), None, None)
    while state.current < 8:
        state.next()
        visited.append(state.current)
        number = state.current
        if number == 8:
            walk.step8()
        else:
            walk.sweep(number, state.step.unlocks)
        assert state.current == number and walk.step_tries(number), number
    assert visited == [1, 2, 3, 5, 6, 7, 8]
    assert state.back() == 7 and state.back() == 6 and state.back() == 5 and state.back() == 3
    last = state.history[-1]
    assert last.readout is not None and last.metrics is not None
    units = T.units_of({**last.metrics, **last.readout.values}, system)
    assert units["ise"] == f"{Q1_UNIT[system]}^2 s" and units["iae"] == f"{Q1_UNIT[system]} s"
    assert units["balanced"] == Q1_UNIT[system]
    q1 = T.frame_for(system).q1  # the module's name of q1: x on the TORA
    state.current = 8
    met8 = state.step.met_means
    assert "theta1" not in last.readout.explanation and "theta1" not in met8
    assert f"|{q1}| < 0.0025 {Q1_UNIT[system]} over the last 3 s" in met8


class _HeadlessTrials:
    """A try is one headless run of the configuration (the presets have ideal sensors: no seeds)."""

    count = 0

    def metrics(self, config: Mapping[str, Any]) -> dict[str, Any]:
        sim = Simulation(dict(config))
        sim.run()
        self.count += 1
        return T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged)


@pytest.mark.parametrize("system", sorted(PRESETS))
def test_a_try_reads_q1_in_its_own_unit_and_band(system: str) -> None:
    sim = Simulation(load_preset(PRESETS[system]).config())
    sim.run()
    m = T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged)
    assert m["settle_band"] == BAND
    # the preset settles into 1e-3 of q1's unit, read off the log (the IWIP's 0.02 rad band would put
    # the TORA's 2 cm start inside it from t = 0)
    assert m["settling_time"] == pytest.approx(_settled_at(np.asarray(sim.log), BAND), abs=2 * sim.dt)
    assert m["settling_time"] > 0.1
    tail = np.abs(np.asarray(sim.log)[np.asarray(sim.log)[:, Lo.L_T] >= sim.t - T.TAIL - 1e-12, Lo.L_TH1])
    assert m["balanced"] is bool(tail.max() < 2.5 * BAND)


def _ise(config: Mapping[str, Any]) -> float:
    """ISE of q1 (q1's unit^2 s) of a headless run, by the rectangle rule over the log."""
    sim = Simulation(dict(config))
    sim.run()
    assert not sim.diverged
    return float(np.sum(np.asarray(sim.log)[:, Lo.L_TH1] ** 2) * sim.dt)


_TUNED: dict[str, AT.TuneResult] = {}


def tuned(system: str) -> AT.TuneResult:
    """The quick tuner's result on ``system``'s preset (seed 0), once per module."""
    if system not in _TUNED:
        _TUNED[system] = AT.autotune(PRESETS[system], seed=0, budget="quick")
    return _TUNED[system]


@pytest.mark.parametrize("system", sorted(PRESETS))
def test_the_tuner_runs_on_the_system_and_names_the_step_that_does_not_apply(system: str) -> None:
    r = tuned(system)
    assert r.completed and [s.number for s in r.steps] == list(range(1, 9))
    step4 = r.to_json()["steps"][3]
    assert step4["applies"] is False and step4["tries"] == [] and "does not apply" in step4["skipped"]
    assert all("applies" not in s for n, s in enumerate(r.to_json()["steps"]) if n != 3)
    assert "Not run: does not apply on the" in r.report_markdown()
    assert set(r.tuned) == {k for k in T.TUNED_KEYS if k not in (T.K_THETA, T.K_UPSILON)}
    assert r.comparison is not None  # the report's figure is a headless rerun's
    assert r.comparison["tuned"]["median"]["ise"] == pytest.approx(_ise({**r.state.base, **r.tuned}), rel=1e-2)


@pytest.mark.parametrize("system", sorted(PRESETS))
def test_the_tuned_gains_fail_no_more_of_step_8_than_the_presets(system: str) -> None:
    """By the tuner's own criterion (step 8's checks on a headless rerun of each gain set)."""
    r = tuned(system)
    frame = T.frame_for(system)
    failed = {}
    for name, cfg in (("preset", dict(r.state.base)), ("tuned", {**r.state.base, **r.tuned})):
        sim = Simulation(cfg)
        sim.run()
        m = T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged)
        failed[name] = sorted(k for k, c in T.SATISFACTORY.check(m, frame).items() if not c["ok"])
    assert len(failed["tuned"]) <= len(failed["preset"]), failed


TORA_WORSE = pytest.mark.xfail(
    strict=True,
    reason="the TORA: the tuned ISE is 2.3e-4 m^2 s against the preset's 1.4e-4: step 8's chattering limit "
    "(50 N m/s, the IWIP's) stops steps 5-6 at omega1 = 512, gamma1 = 2 (docs/systems.md)",
)


@pytest.mark.parametrize("system", [pytest.param("tora", marks=TORA_WORSE), "acrobot"])
def test_the_tuned_gains_have_an_ise_no_larger_than_the_presets(system: str) -> None:
    """The independent check: rerun both gain sets with Simulation and compare the ISE of q1."""
    r = tuned(system)
    preset, mine = _ise(dict(r.state.base)), _ise({**r.state.base, **r.tuned})
    assert math.isfinite(mine) and mine <= preset, (mine, preset)
