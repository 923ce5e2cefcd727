"""Figures the docs quote, rerun: scenario 2's inertia margin is necessary, not sufficient (a family
of plants with Remark 7's Theta, runs near the margin that need more than 10 s), and the Metrics
section's chattering figures, each under the reading it names."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from iwip_lab.studies.claim_criteria import k1_bounded, reaching_time
from iwip_lab.studies.s2_family import FAMILY_I, family_plants
from iwip_lab.studies.sweep import RunOutcome, RunSpec, run_batch
from sim_core import Simulation
from sim_core import metrics as metrics_mod
from sim_core.analysis import analyse
from sim_core.config.readings import REMARK7_THETA
from sim_core.config.scenario import scenario_overrides

pytestmark = pytest.mark.integration  # runs of 10-30 s

ROOT = Path(__file__).resolve().parents[2]
CONCEPTS = " ".join((ROOT / "docs" / "concepts.md").read_text().split())
REPRODUCTION = " ".join((ROOT / "docs" / "reproduction.md").read_text().split())
README = " ".join((ROOT / "README.md").read_text().split())
LONG_FAMILY = (0.024, 0.03, 0.04, 0.05)  # kg m^2: the plants the docs quote at 20 s too


def s2(reading: str, **extra: float) -> dict[str, object]:
    return scenario_overrides("sim-s2", reading=reading, overrides={k.replace("__", "."): v for k, v in extra.items()})


@pytest.fixture(scope="module")
def runs() -> dict[str, RunOutcome]:
    margin = analyse(Simulation(s2("lab-choices")).config).margin
    assert margin is not None and margin.percent is not None
    specs = {}
    for plant in (values for _, values in family_plants()):
        own = {k.replace(".", "__"): v for k, v in plant.items()}
        specs[f"I={plant['plant.I']:g}"] = s2("remark7-plant", **own)
        if plant["plant.I"] in LONG_FAMILY:
            specs[f"I={plant['plant.I']:g} 20s"] = s2("remark7-plant", **own, sim__duration=20.0)
    for factor in (0.85, 0.9):
        for theta1_0 in (math.pi / 2, 0.1):
            for duration in (10.0, 20.0):
                specs[f"{factor}x {theta1_0:.2g} {duration:g}s"] = s2(
                    "lab-choices",
                    uncertainty__dI=factor * margin.percent,
                    init__theta1=theta1_0,
                    sim__duration=duration,
                )
    done = run_batch([RunSpec(i, label, cfg, keep_log=True) for i, (label, cfg) in enumerate(specs.items())], workers=2)
    return {o.label: o for o in done}


def test_among_plants_with_remark7s_theta_dI_below_alpha1_is_not_sufficient(runs: dict[str, RunOutcome]) -> None:
    holds, thetas = {}, set()
    for inertia in FAMILY_I:
        o = runs[f"I={inertia:g}"]
        sim = Simulation(o.config)
        assert sim.model.Theta == pytest.approx(REMARK7_THETA, abs=5e-5)  # the paper's 0.0092, to its 2 figures
        thetas.add(round(sim.model.Theta, 12))
        d_inertia = sim.plant.I - sim.model.I
        assert d_inertia == pytest.approx(2 * inertia)  # 200 % on I
        holds[inertia] = o.stable and k1_bounded(o)  # claim 5's criterion on its 200 % run
    assert len(thetas) == 1  # one Theta across the family
    assert holds == {0.01: True, 0.015: True, 0.021: True, 0.024: False, 0.03: False, 0.04: False, 0.05: False}
    long = {i: runs[f"I={i:g} 20s"] for i in LONG_FAMILY}
    assert long[0.024].stable and k1_bounded(long[0.024]) and not any(long[i].stable for i in LONG_FAMILY[1:])
    reaching = reaching_time(long[0.024])
    assert f"(given 20 s, I = 0.024 balances, reaching at {reaching:.3g} s; 0.03 to 0.05 still fail)" in README
    assert f"Given 20 s, I = 0.024 balances (reaching at {reaching:.3g} s) and 0.03 to 0.05 still fail" in CONCEPTS
    alpha1 = Simulation(runs["I=0.024"].config).config["controller.astw.alpha1"]
    assert 2 * 0.024 < alpha1  # fails with dI = 0.048 < alpha1 = 0.05: necessary, not sufficient
    tail = runs["I=0.024"].tail_max_abs_theta1
    assert "I = 0.01, 0.015 and 0.021 kg m^2 and fails from I = 0.024 (dI = 0.048 < 0.05;" in CONCEPTS
    assert f"|theta1| {tail:.2g} rad over the last 2 s), 0.03, 0.04 and 0.05" in CONCEPTS
    assert (
        "claim holds for I = 0.015 and 0.021 kg m^2 and fails from I = 0.024, where dI = 0.048 < 0.05" in REPRODUCTION
    )


def test_near_the_margin_reaching_outlasts_the_10_s_run(runs: dict[str, RunOutcome]) -> None:
    tails = {label: o.tail_max_abs_theta1 for label, o in runs.items() if "x " in label}
    failing = {"0.9x 1.6 10s", "0.9x 0.1 10s", "0.85x 1.6 10s"}
    for label, tail in tails.items():
        assert (tail > 0.05) == (label in failing), (label, tail)
    assert max(tails[k] for k in tails if k.endswith("20s")) < 0.0003  # given 20 s, all balance
    assert f"fails from pi/2 (|theta1| up to {tails['0.9x 1.6 10s']:.1g} rad over its last 2 s)" in CONCEPTS
    assert f"from 0.1 rad ({tails['0.9x 0.1 10s']:.2g} rad); at 0.85 times it fails from pi/2" in CONCEPTS
    assert f"({tails['0.85x 1.6 10s']:.2g} rad). Given 20 s, 0.9 and 0.85 times balance" in CONCEPTS
    # sigma's input gain Theta (alpha1 - dI) / I_true at 0.9 times the margin, against dI = 0
    nominal, near = Simulation(s2("lab-choices", uncertainty__dI=0.0)), Simulation(runs["0.9x 1.6 10s"].config)
    alpha1 = near.config["controller.astw.alpha1"]

    def gain(sim: Simulation) -> float:
        return sim.model.Theta * (alpha1 - (sim.plant.I - sim.model.I)) / sim.plant.I

    assert f"sigma's input gain is {gain(nominal) / gain(near):.0f} times smaller" in CONCEPTS
    assert f"sigma's input gain {gain(nominal) / gain(near):.0f} times smaller, outlasts it (given 20 s" in README
    assert f"I_true {near.plant.I / near.model.I:.2f} times larger" in CONCEPTS


def test_the_margin_is_stated_as_necessary_with_its_unit_scale() -> None:
    for text in (CONCEPTS, REPRODUCTION, README):
        assert "necessary, not sufficient" in text and "alpha1/kappa" in text
    wrong = "from theta1(0) = 0.1 rad the run already fails at 0.9"
    for page in (ROOT / "docs").glob("*.md"):
        assert wrong not in " ".join(page.read_text().split()), page


def test_the_metrics_sections_chattering_figures_name_their_reading() -> None:
    """Experiment 1's SMC, chattering of its output (N m/s), testbed and ideal sensors, per reading."""
    figures = {}
    for reading in ("lab-choices", "remark7-plant"):
        for sensors in ("testbed", "ideal"):
            sim = Simulation(scenario_overrides("exp1-smc", reading=reading, overrides={"sensors.mode": sensors}))
            sim.run()
            figures[reading, sensors] = metrics_mod.compute(sim.log, sim.dt)["chattering_cmd"]
    lab, r7 = (f"{figures[r, 'testbed']:.3g}" for r in ("lab-choices", "remark7-plant"))
    lab_ideal, r7_ideal = (f"{figures[r, 'ideal']:.2g}" for r in ("lab-choices", "remark7-plant"))
    assert (
        f"`chattering_cmd`: {lab} N m/s with the inclinometer's noise, {lab_ideal} with ideal sensors under "
        f"`--reading lab-choices`; {r7} and {r7_ideal} under the default `remark7-plant`)" in CONCEPTS
    )
