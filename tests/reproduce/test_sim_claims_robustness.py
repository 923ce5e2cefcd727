"""The simulation claims' gains, effort, margins and robustness flags (issue 29, items 3, 5, 7), on synthetic runs."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from iwip_lab.studies import claims_simulations as simulations
from iwip_lab.studies.reproduce import RUN_LENGTH_FACTOR, S3_FINE_DT, plan
from iwip_lab.studies.s2_family import FAMILY_I, FamilyRow, family_plants, margin_summary
from iwip_lab.studies.sweep import RunOutcome
from sim_core.config.values import resolve
from sim_core.engine import layout as Lo

from .synthetic import Signal, outcome, results


def square(a: float, hz: float = 5.0) -> Callable[[np.ndarray], np.ndarray]:
    """A square wave of amplitude ``a`` (N m) at ``hz``: 2 hz jumps of 2 a per second, total variation 4 a hz N m/s."""
    return lambda t: a * np.sign(np.sin(2.0 * np.pi * hz * t + 0.1))


def rise_fall(t: np.ndarray) -> np.ndarray:
    return 50.0 + 1000.0 * t * np.exp(-t)  # k1: rises, peaks at t = 1 s, falls back


def ramp(t: np.ndarray) -> np.ndarray:
    return 50.0 + 500.0 * t  # k1: climbs at a constant rate for the whole run


def s3_pair(k1: Signal, astw_tau: float = 1.0, dt: float = 0.01) -> dict[str, RunOutcome]:
    """An ASTW that rejects D better than the STW after the transient (error 0.01 vs 0.03 rad)."""
    astw = outcome(
        "astw",
        t_end=60.0,
        dt=dt,
        theta1=lambda t: np.where(t < 3.0, 1.5, 0.0) + 0.01 * np.sin(5.0 * t),
        k1=k1,
        tau=square(astw_tau),
    )
    stw = outcome(
        "stw",
        t_end=60.0,
        dt=dt,
        theta1=lambda t: np.where(t < 2.0, 1.5, 0.0) + 0.03 * np.sin(5.0 * t),
        k1=195.0,
        tau=square(1.0),
    )
    return {"astw": astw, "stw": stw}


def test_s3_astw_whose_k1_ramps_for_the_whole_run_fails_the_gains_condition() -> None:
    bounded = simulations.check_s3_rejection(results(s3=s3_pair(rise_fall)))
    assert bounded.verdict == "reproduced"  # all five conditions
    ramping = simulations.check_s3_rejection(results(s3=s3_pair(ramp)))
    assert ramping.verdict == "partly"  # better error, but k1 never stops growing: gains overestimated
    t_last = 60.0 - 0.01
    assert ramping.numbers["peak_k1_astw"] == pytest.approx(50.0 + 500.0 * t_last)
    assert ramping.numbers["final_k1_astw"] == pytest.approx(50.0 + 500.0 * t_last)
    # k1 bounded's margin: 1 - (max over the last quarter) / (max before) = 1 - k1(60) / k1(45)
    assert ramping.margins["ASTW k1 bounded"] == pytest.approx(
        1.0 - (50.0 + 500.0 * t_last) / (50.0 + 500.0 * 44.99), rel=1e-3
    )
    assert ramping.margins["ASTW k1 bounded"] < 0 < bounded.margins["ASTW k1 bounded"]


def test_s3_astw_that_chatters_more_than_the_stw_fails_the_effort_condition() -> None:
    claim = simulations.check_s3_rejection(results(s3=s3_pair(rise_fall, astw_tau=10.0)))
    assert claim.verdict == "partly"
    # the square wave's total variation per second: 4 a hz (N m/s), over the window after the transient
    assert claim.numbers["torque_tv_astw"] == pytest.approx(4 * 10.0 * 5.0, rel=0.05)
    assert claim.numbers["torque_tv_stw"] == pytest.approx(4 * 1.0 * 5.0, rel=0.05)
    assert claim.numbers["peak_tau_whole_astw"] == pytest.approx(10.0)
    assert claim.numbers["saturated_time_astw"] == 0.0
    assert claim.margins["torque TV at most the STW's"] == pytest.approx(1.0 - 10.0, rel=0.02)


def test_a_scenario3_verdict_that_differs_between_the_dt_runs_is_flagged() -> None:
    coarse = s3_pair(ramp, astw_tau=10.0)  # 3 of 5: k1 ramps and the torque chatters
    fine = s3_pair(rise_fall, dt=0.005)  # 5 of 5
    claim = simulations.check_s3_rejection(results(s3=coarse, s3_fine=fine))
    assert claim.verdict == "partly"  # the preset's sample time decides
    assert claim.fragile[0] == "changes with dt: partly at dt = 10 ms, reproduced at dt = 5 ms"
    assert claim.numbers["dt = 5 ms: peak_k1_astw"] == pytest.approx(rise_fall(np.array(1.0)), rel=1e-4)
    assert "At dt = 5 ms: reproduced" in claim.evidence
    # the same verdict but a condition that flips with dt is flagged too
    flip = simulations.check_s3_rejection(
        results(s3=s3_pair(ramp), s3_fine=s3_pair(rise_fall, astw_tau=10.0, dt=0.005))
    )
    assert flip.verdict == "partly" and flip.fragile[0].startswith("changes with dt: verdict partly at both")
    assert "ASTW k1 bounded (fails at dt = 10 ms)" in flip.fragile[0]
    same = simulations.check_s3_rejection(results(s3=s3_pair(rise_fall), s3_fine=s3_pair(rise_fall, dt=0.005)))
    assert not any(f.startswith("changes with dt") for f in same.fragile)


def entering(at: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda t: np.where(t < at, 0.5, 0.0)


def s2_levels(t_end: float, reach_200: float) -> list[RunOutcome]:
    """Scenario 2's four levels; the 200 % run swings (0.5 rad, sigma off the band) until ``reach_200`` s."""
    runs = []
    for lvl, at in ((0.0, 1.0), (50.0, 2.0), (100.0, 3.0), (200.0, reach_200)):
        runs.append(
            outcome(
                config={"uncertainty.dI": lvl, "uncertainty.dm0": lvl},
                t_end=t_end,
                theta1=entering(at),
                sigma=entering(at),
                k1=rise_fall,
                label=f"{lvl:g} %",
            )
        )
    return runs


def test_a_scenario2_verdict_that_changes_with_the_run_length_is_flagged() -> None:
    r = results(s2=s2_levels(10.0, 12.0), s2_long=s2_levels(20.0, 12.0))
    c200 = simulations.check_s2_200(r)
    assert c200.verdict == "not reproduced"  # 10 s: still 0.5 rad off at the end
    assert c200.fragile[0] == "changes with run length (10 s vs 20 s): not reproduced at 10 s, reproduced at 20 s"
    assert c200.numbers["20 s: stable"] is True
    reaching = simulations.check_s2_reaching(r)
    assert reaching.verdict == "partly"  # 200 % never reaches in 10 s
    assert reaching.fragile[0].startswith("changes with run length (10 s vs 20 s): partly at 10 s, reproduced at 20 s")
    # without the long runs: no flag (and the claims are what they were)
    alone = simulations.check_s2_200(results(s2=s2_levels(10.0, 12.0)))
    assert alone.fragile == () and alone.verdict == "not reproduced"


def test_reaching_near_the_end_of_the_run_is_fragile() -> None:
    claim = simulations.check_s2_reaching(results(s2=s2_levels(10.0, 9.5)))
    assert claim.verdict == "reproduced"
    assert claim.margins["200 % reaches"] == pytest.approx(1.0 - 9.5 / 10.0, abs=2e-3)  # 5 % of the run left
    assert claim.margins["200 % not before 100 %"] == pytest.approx(9.5 / 3.0 - 1.0, abs=2e-3)
    assert any(f.startswith("200 % reaches: +5%") for f in claim.fragile)


MU_EPS = ((1e-3, 1e-2), (1e-3, 1e-1), (5.0, 1.0), (0.5, 1e-2))


def oscillating(t: np.ndarray) -> np.ndarray:
    """A bounded 0.057 rad oscillation (rad)."""
    return 0.057 * np.sin(3.0 * t + 0.3)


def decaying(a: float) -> Signal:
    """theta1 = a e^(-2 t) (rad)."""
    return lambda t: a * np.exp(-2.0 * t)


def test_margins_of_the_scenario1_claims() -> None:
    # (5, 1) oscillates 0.057 rad (bounded): "not stable" by 14 % only; (0.5, 1e-2) diverges
    runs = []
    for i, (mu, eps) in enumerate(MU_EPS):
        th = oscillating if (mu, eps) == (5.0, 1.0) else decaying(1.0 + i)
        status = "diverged" if (mu, eps) == (0.5, 1e-2) else "ok"
        runs.append(
            outcome(
                config={"controller.astw.mu": mu, "controller.astw.eps": eps},
                theta1=th,
                status=status,
                label=f"mu={mu}, eps={eps}",
            )
        )
    unstable = simulations.check_s1_unstable_mu_eps(results(s1_case2=runs))
    assert unstable.verdict == "reproduced"
    tail = runs[2].tail_max_abs_theta1
    assert tail == pytest.approx(0.057, rel=1e-3)
    assert unstable.margins["not stable mu=5.0, eps=1.0"] == pytest.approx(tail / 0.05 - 1.0)  # +14 %
    assert unstable.margins["not stable mu=0.5, eps=0.01"] == math.inf  # diverged: not stable whatever the band
    assert unstable.fragile == ("not stable mu=5.0, eps=1.0: +14% from its threshold",)
    # "in the two lowest ISE": against the second lowest of the others' ISE; a e^(-2t) has ISE a^2/4 rad^2 s,
    # so (1e-3, 1e-2) (a = 1) has 0.25 against (1e-3, 1e-1)'s 1.0 (the 0.057 rad oscillation's 0.016 is lower)
    best = simulations.check_s1_best_mu_eps(results(s1_case2=runs))
    assert best.margins["mu=0.001, eps=0.01 in the two lowest ISE"] == pytest.approx(1.0 - 0.25 / 1.0, rel=1e-2)
    stab = simulations.check_s1_stabilises(
        results(
            s1_case1=[
                outcome(
                    config={"controller.astw.omega1": 105.0, "controller.astw.gamma1": 57.0},
                    theta1=lambda t: 0.04 * np.cos(2.0 * np.pi * t),
                    tau=lambda t: np.where(t < 1.0, 10.0, 0.05),
                )
            ]
        )
    )
    assert stab.margins["stable"] == pytest.approx(0.2)  # 0.04 rad in a 0.05 rad band
    assert stab.margins["torque to zero"] == pytest.approx(1.0 - 0.05 / (0.01 * 10.0))
    assert stab.fragile == ()


def test_the_family_of_plants_has_remark7s_theta_and_the_plan_holds_the_extra_runs() -> None:
    # Remark 7's plant (reading remark7-plant): 1 kg rim wheel 0.12-0.135 m at 0.14 m, 0.3 kg body at 0.05 m
    i2 = 0.5 * 1.0 * (0.135**2 + 0.12**2)
    inertia = 0.3 * 0.05**2 + 1.0 * 0.14**2 + 0.0008
    theta = i2 * inertia / (inertia + i2)
    assert theta == pytest.approx(0.0092, abs=5e-5)
    plants = family_plants()
    assert [p["plant.I"] for _, p in plants] == list(FAMILY_I)
    for _, p in plants:
        assert p["plant.i2"] * p["plant.I"] / (p["plant.I"] + p["plant.i2"]) == pytest.approx(theta, rel=1e-12)
        assert p["plant.m0"] == pytest.approx(0.3 * 0.05 + 1.0 * 0.14)
    specs = plan(reading="lab-choices")
    by = {g: [s for s in specs if s.group == g] for g in ("s3", "s3-fine", "s2", "s2-long", "s2-family")}
    assert [resolve(s.config)["sim.dt"] for s in by["s3-fine"]] == [S3_FINE_DT, S3_FINE_DT]
    assert {resolve(s.config)["sim.dt"] for s in by["s3"]} == {1e-3}
    for short, long in zip(by["s2"], by["s2-long"], strict=True):
        assert resolve(long.config)["sim.duration"] == RUN_LENGTH_FACTOR * resolve(short.config)["sim.duration"]
    assert len(by["s2-family"]) == len(FAMILY_I)


def row(inertia: float, inside: bool, verdict: str, long: str | None, reaching_long: float | None) -> FamilyRow:
    return FamilyRow(inertia, 0.01, 0.0092, 2 * inertia, 0.05, inside, verdict, long, 0.0, 1.0, 1.0, reaching_long)


def test_the_family_summary_tells_necessary_from_sufficient_and_the_horizon() -> None:
    rows = [
        row(0.02, True, "reproduced", "reproduced", 5.0),
        row(0.03, False, "not reproduced", "not reproduced", None),
    ]
    assert "Every plant inside the margin holds" in margin_summary(rows)
    late = [*rows, row(0.024, True, "not reproduced", "reproduced", 10.7)]
    text = margin_summary(late)
    assert "necessary, not sufficient" in text and "I = 0.024" in text and "finite horizon" in text
    assert "10.7 s" in text
    never = [*rows, row(0.024, True, "not reproduced", "not reproduced", None)]
    assert "still fails for 1 of them" in margin_summary(never)


@pytest.mark.integration  # eight runs of sim-s2 (10 and 20 s)
@pytest.mark.parametrize("fraction", [0.85, 0.9])
def test_inside_the_margin_reaching_outlasts_a_10s_run_but_not_a_20s_one(fraction: float) -> None:
    """The finite-horizon reason for the 0.9x case (issue 29, item 5): sim-s2 (reading lab-choices) at
    ``fraction`` of the margin dI < alpha1, from pi/2, is off the upright after 10 s and balanced after 20 s."""
    from sim_core import Simulation
    from sim_core.analysis.report import analyse
    from sim_core.config.presets import load_preset

    base = load_preset("sim-s2").config({})
    mg = analyse(base).margin
    assert mg is not None and mg.percent is not None
    assert mg.percent == pytest.approx(100.0 * 0.05 / (1.0 * 0.25**2 + 1.0 * 0.3**2 + 0.01))  # alpha1 / I_model
    tails = {}
    for duration in (10.0, 20.0):
        sim = Simulation({**base, "uncertainty.dI": fraction * mg.percent, "sim.duration": duration})
        sim.run()
        assert not sim.diverged
        tails[duration] = float(np.max(np.abs(sim.log[-2000:, Lo.L_TH1])))  # the last 2 s at 1 ms
    assert tails[10.0] > 0.05  # not stable by the claims' band: reaching (8.7 s, 10.4 s) outlasts the run
    assert tails[20.0] < 1e-3  # balanced given twice the time
