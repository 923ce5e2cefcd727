"""The claim checks on synthetic runs: each verdict follows the numbers, in both directions."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from iwip_lab.studies import claim_criteria as criteria
from iwip_lab.studies import claims
from iwip_lab.studies import claims_experiments as experiments
from iwip_lab.studies import claims_simulations as simulations
from iwip_lab.studies.report_render import Heading, to_html, to_markdown
from iwip_lab.studies.reproduce_report import report_blocks
from iwip_lab.studies.sweep import RunOutcome
from sim_core import metrics as metrics_mod
from sim_core.engine import layout as Lo

from .synthetic import Signal, outcome, results


def decaying(t: np.ndarray) -> np.ndarray:
    return 1.5 * np.exp(-2.0 * t)


def swinging(t: np.ndarray) -> np.ndarray:
    return 1.0 * np.sin(3.0 * t)


def scaled(a: float, bump: float = 0.0) -> Callable[[np.ndarray], np.ndarray]:
    """a * decaying(t), plus ``bump`` rad on [20, 21) s (a push's response)."""
    return lambda t: a * decaying(t) + bump * np.where((t >= 20.0) & (t < 21.0), 1.0, 0.0)


def square(a: float) -> Callable[[np.ndarray], np.ndarray]:
    """A 100/pi Hz square wave of amplitude ``a``: its total variation scales with ``a``."""
    return lambda t: a * np.sign(np.sin(200.0 * t))


def test_verdict_of_counts_conditions() -> None:
    assert criteria.verdict_of(3, 3) == "reproduced"
    assert criteria.verdict_of(1, 3) == "partly"
    assert criteria.verdict_of(0, 3) == "not reproduced"
    assert criteria.verdict_of(0, 0) == "not checked"


def test_reaching_time_is_the_entry_into_the_band_for_good() -> None:
    o = outcome(sigma=lambda t: np.exp(-t))  # |sigma| < 0.01 from t = ln 100 = 4.605 s on
    assert criteria.reaching_time(o) == pytest.approx(math.log(100.0), abs=0.011)
    assert criteria.reaching_time(outcome(sigma=lambda t: 0.5 * np.sin(t))) == math.inf
    # a late excursion out of the band moves the reaching time past it
    late = outcome(sigma=lambda t: np.where((t > 7.0) & (t < 7.5), 0.1, 0.0))
    assert criteria.reaching_time(late) == pytest.approx(7.5, abs=0.011)


def test_k1_bounded_means_stopped_growing() -> None:
    assert not criteria.k1_bounded(outcome(k1=lambda t: 50.0 + 100.0 * t))  # still growing at the end
    assert criteria.k1_bounded(outcome(k1=lambda t: 50.0 + 1000.0 * t * np.exp(-t)))  # rose, then fell
    assert criteria.k1_bounded(outcome(k1=17.5))  # constant
    assert not criteria.k1_bounded(outcome(k1=lambda t: np.where(t > 5.0, np.nan, 1.0)))


MU_EPS = {(1e-3, 1e-2), (1e-3, 1e-1), (5.0, 1.0), (0.5, 1e-2)}


def case2(unstable: set[tuple[float, float]]) -> list[RunOutcome]:
    return [
        outcome(
            config={"controller.astw.mu": mu, "controller.astw.eps": eps},
            theta1=swinging if (mu, eps) in unstable else scaled(1.0 + mu + eps),
            label=f"sim-s1-case2: mu={mu}, eps={eps}",
        )
        for mu, eps in sorted(MU_EPS)
    ]


def test_unstable_mu_eps_verdict_follows_the_runs() -> None:
    both = {(5.0, 1.0), (0.5, 1e-2)}
    assert simulations.check_s1_unstable_mu_eps(results(s1_case2=case2(both))).verdict == "reproduced"
    assert simulations.check_s1_unstable_mu_eps(results(s1_case2=case2({(5.0, 1.0)}))).verdict == "partly"
    assert simulations.check_s1_unstable_mu_eps(results(s1_case2=case2(set()))).verdict == "not reproduced"
    # and the paper's best pairs: stable and the two lowest ISE (they decay from the smallest amplitude)
    assert simulations.check_s1_best_mu_eps(results(s1_case2=case2(both))).verdict == "reproduced"
    partly = simulations.check_s1_best_mu_eps(results(s1_case2=case2({(1e-3, 1e-1)})))
    assert partly.verdict == "partly" and "not stable" in partly.evidence


def test_missing_runs_are_not_checked() -> None:
    found = claims.evaluate(results())
    assert len(found) == len(claims.CHECKS) >= 12
    assert {c.verdict for c in found} == {"not checked"}


def s2(levels: dict[float, tuple[Signal, Signal, Signal]]) -> list[RunOutcome]:
    return [
        outcome(config={"uncertainty.dI": lvl, "uncertainty.dm0": lvl}, theta1=th, sigma=sg, k1=k1, label=f"{lvl:g} %")
        for lvl, (th, sg, k1) in levels.items()
    ]


def entering(at: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda t: np.where(t < at, 0.5, 0.0)


def test_s2_200_needs_stability_and_bounded_gains() -> None:
    rise_fall: Signal = lambda t: 1000.0 * t * np.exp(-t)  # noqa: E731
    ramp: Signal = lambda t: 100.0 * t  # noqa: E731
    ok = results(s2=s2({200.0: (decaying, entering(2.0), rise_fall)}))
    assert simulations.check_s2_200(ok).verdict == "reproduced"
    growing = results(s2=s2({200.0: (decaying, entering(2.0), ramp)}))
    assert simulations.check_s2_200(growing).verdict == "partly"
    fallen = results(s2=s2({200.0: (swinging, swinging, rise_fall)}))
    claim = simulations.check_s2_200(fallen)
    assert claim.verdict == "not reproduced" and claim.numbers["stable"] is False


def test_s2_reaching_time_must_grow_with_the_level() -> None:
    def study(times: list[float | None]) -> criteria.Results:
        levels: dict[float, tuple[Signal, Signal, Signal]] = {}
        for lvl, at in zip((0.0, 50.0, 100.0, 200.0), times, strict=True):
            levels[lvl] = (decaying, entering(at) if at is not None else swinging, 1.0)
        return results(s2=s2(levels))

    assert simulations.check_s2_reaching(study([1.0, 2.0, 3.0, 5.0])).verdict == "reproduced"
    assert simulations.check_s2_reaching(study([1.0, 2.0, None, None])).verdict == "partly"
    assert simulations.check_s2_reaching(study([3.0, 2.0, 4.0, 5.0])).verdict == "not reproduced"
    assert simulations.check_s2_reaching(study([1.0, None, None, None])).verdict == "not reproduced"
    assert simulations.check_s2_reaching(study([1.0, None, 3.0, 4.0])).verdict == "not reproduced"


def experiment(
    amplitude: dict[str, float],
    chatter: dict[str, float],
    push: dict[str, float] | None = None,
    offset: dict[str, float] | None = None,
) -> dict:
    """Four runs: theta1 = amplitude * decay + offset[c] (+ a bump after t = 20 s of height push[c]),
    the controller's output u_cmd and the torque tau a square wave of amplitude chatter[c]."""
    out = {}
    for c in criteria.PAPER_CONTROLLERS:
        bump = (push or {}).get(c, 0.0)
        off = (offset or {}).get(c, 0.0)

        def theta1(t: np.ndarray, a: float = amplitude[c], b: float = bump, o: float = off) -> np.ndarray:
            return scaled(a, b)(t) + o

        out[c] = outcome(
            c,
            config={"push.t": 20.0 if push else math.inf},
            t_end=24.0,
            theta1=theta1,
            tau=square(chatter[c]),
            u_cmd=square(chatter[c]),
        )
    return out


EVEN = {"smc": 1.0, "stw": 1.0, "rise": 1.0, "astw": 1.0}


def test_table1_claim_counts_ise_and_iae_in_both_experiments() -> None:
    astw_best = {"smc": 3.0, "stw": 2.0, "rise": 4.0, "astw": 1.0}
    astw_worst = {"smc": 3.0, "stw": 2.0, "rise": 4.0, "astw": 5.0}
    good = experiments.check_exp_table1(results(exp1=experiment(astw_best, EVEN), exp2=experiment(astw_best, EVEN)))
    assert good.verdict == "reproduced"
    half = experiments.check_exp_table1(results(exp1=experiment(astw_best, EVEN), exp2=experiment(astw_worst, EVEN)))
    assert half.verdict == "partly" and "ASTW rank 4/4" in half.evidence
    bad = experiments.check_exp_table1(results(exp1=experiment(astw_worst, EVEN), exp2=experiment(astw_worst, EVEN)))
    assert bad.verdict == "not reproduced"


def test_chattering_claim_compares_smc_with_stw_and_astw() -> None:
    def verdict(chatter: dict[str, float]) -> str:
        return experiments.check_exp1_chattering(results(exp1=experiment(EVEN, chatter))).verdict

    assert verdict({"smc": 3.0, "stw": 1.0, "rise": 5.0, "astw": 2.0}) == "reproduced"  # RISE not compared
    assert verdict({"smc": 3.0, "stw": 1.0, "rise": 0.5, "astw": 4.0}) == "partly"
    assert verdict({"smc": 1.0, "stw": 2.0, "rise": 0.5, "astw": 4.0}) == "not reproduced"


def test_chattering_claim_tells_noise_amplification_from_switching() -> None:
    testbed = {"smc": 3.0, "stw": 1.0, "rise": 0.5, "astw": 2.0}
    # with ideal sensors the SMC's output is quiet: its chattering on the testbed was amplified noise
    noise = experiments.check_exp1_chattering(
        results(exp1=experiment(EVEN, testbed), exp1_ideal=experiment(EVEN, {**testbed, "smc": 0.01}))
    )
    assert noise.verdict == "partly"  # SMC above both with testbed sensors only
    ideal, real = noise.numbers["chattering_cmd ideal smc"], noise.numbers["chattering_cmd testbed smc"]
    assert ideal == pytest.approx(real * 0.01 / 3.0, rel=1e-9)  # the total variation scales with the amplitude
    switching = experiments.check_exp1_chattering(
        results(exp1=experiment(EVEN, testbed), exp1_ideal=experiment(EVEN, testbed))
    )
    assert switching.verdict == "reproduced" and "ideal sensors" in switching.evidence


def test_chattering_claim_reads_the_controller_output_not_the_torque() -> None:
    exp = experiment(EVEN, {"smc": 3.0, "stw": 1.0, "rise": 0.5, "astw": 2.0})
    for o in exp.values():  # the same applied torque for all: only u_cmd differs
        assert o.log is not None
        o.log[:, Lo.L_TAU] = square(1.0)(o.log[:, Lo.L_T])
        o.metrics.update(metrics_mod.compute(o.log, o.dt))
    assert experiments.check_exp1_chattering(results(exp1=exp)).verdict == "reproduced"


def test_push_claims_use_the_window_after_the_push() -> None:
    def exp2(push: dict[str, float]) -> criteria.Results:
        # the before-push error favours the opposite order: only the window may decide
        before = {"smc": 0.1, "stw": 5.0, "rise": 0.1, "astw": 5.0}
        return results(exp2=experiment(before, EVEN, push))

    good = exp2({"astw": 0.01, "stw": 0.02, "rise": 0.05, "smc": 0.04})
    assert experiments.check_exp2_push(good).verdict == "reproduced"
    assert experiments.check_exp2_astw_vs_stw(good).verdict == "reproduced"
    mixed = exp2({"astw": 0.01, "stw": 0.045, "rise": 0.05, "smc": 0.04})
    assert experiments.check_exp2_push(mixed).verdict == "partly"
    assert (
        experiments.check_exp2_push(exp2({"astw": 0.06, "stw": 0.07, "rise": 0.05, "smc": 0.04})).verdict
        == "not reproduced"
    )
    assert experiments.check_exp2_astw_vs_stw(exp2({"astw": 0.06, "stw": 0.02, "rise": 0.05, "smc": 0.04})).verdict == (
        "not reproduced"
    )


def test_push_claims_are_decided_by_the_figures_corrected_for_the_error_before_the_push() -> None:
    push = {"astw": 0.01, "stw": 0.02, "rise": 0.05, "smc": 0.04}
    # ASTW and STW sit 0.04 rad off (inside the 0.05 rad band: balanced) before and after the push:
    # raw, they lose to RISE and SMC
    off = {"astw": 0.04, "stw": 0.04, "rise": 0.0, "smc": 0.0}
    r = results(exp2=experiment(EVEN, EVEN, push, off))
    claim = experiments.check_exp2_push(r)
    assert claim.verdict == "reproduced"
    assert claim.numbers["push_ise astw"] > claim.numbers["push_ise smc"]  # raw: the offset dominates
    # corrected: the bump alone, 0.01^2 rad^2 over 1 s (the correction is exact for a constant offset)
    assert claim.numbers["push_ise_corrected astw"] == pytest.approx(0.01**2 * 1.0, rel=1e-6)
    assert claim.numbers["push_peak astw"] == pytest.approx(0.05, rel=1e-6)
    assert claim.numbers["push_peak_corrected astw"] == pytest.approx(0.01, rel=1e-6)
    assert experiments.check_exp2_astw_vs_stw(r).verdict == "reproduced"


def s3_run(controller: str, theta1: Signal) -> RunOutcome:
    return outcome(controller, t_end=60.0, theta1=theta1)


def test_s3_is_judged_after_the_initial_transient_of_both_runs() -> None:
    # the ASTW swings longer from pi/2 (larger whole-run ISE) but rejects D better afterwards
    astw = s3_run("astw", lambda t: np.where(t < 8.0, 1.5, 0.0) + 0.01 * np.sin(5.0 * t))
    stw = s3_run("stw", lambda t: np.where(t < 2.0, 1.5, 0.0) + 0.03 * np.sin(5.0 * t))
    claim = simulations.check_s3_rejection(results(s3={"astw": astw, "stw": stw}))
    assert astw.metrics["ise"] > stw.metrics["ise"]
    assert claim.verdict == "reproduced" and claim.numbers["t_w"] == pytest.approx(8.0)
    assert "[8, 60]" in claim.evidence
    # the other way round: the STW has the lower error after the transient (only the gains and effort hold:
    # k1 constant, no torque in either run)
    worse = s3_run("astw", lambda t: np.where(t < 8.0, 1.5, 0.0) + 0.04 * np.sin(5.0 * t))
    lost = simulations.check_s3_rejection(results(s3={"astw": worse, "stw": stw}))
    assert (
        lost.verdict == "partly" and sum(m > 0 for k, m in lost.margins.items() if "STW's" in k and "TV" not in k) == 0
    )
    # a run that never ends its transient (never holds |theta1| < 0.05 rad for 1 s) fails the three error conditions
    falls = s3_run("stw", lambda t: 0.5 * np.sin(t))
    assert simulations.check_s3_rejection(results(s3={"astw": astw, "stw": falls})).verdict == "reproduced"
    fallen = simulations.check_s3_rejection(results(s3={"astw": falls, "stw": stw}))
    assert fallen.verdict == "partly" and "ASTW: transient never ends" in fallen.evidence


def test_convergence_claim_uses_the_dwell() -> None:
    # the ASTW enters the 0.01 rad band 0.5 s before the end and no sooner: no settling time at all
    amp = {"smc": 1.0, "stw": 1.0, "rise": 1.0, "astw": 1.0}
    exp = experiment(amp, EVEN)
    log = exp["astw"].log
    assert log is not None
    t = log[:, Lo.L_T]
    log[:, Lo.L_TH1] = np.where(t < 23.5, 0.037 * np.sin(40.0 * t) + 0.02, 0.0)
    exp["astw"].metrics.update(metrics_mod.compute(log, 0.01))
    assert metrics_mod.compute(log, 0.01, settling_dwell=0.0)["settling_time"] == pytest.approx(23.5)
    claim = experiments.check_exp1_convergence(results(exp1=exp))
    assert claim.verdict == "not reproduced" and "ASTW never" in claim.evidence
    assert math.isinf(claim.numbers["settling_time astw"])


def test_a_claim_that_does_not_reproduce_stays_in_the_report() -> None:
    claim = criteria.Claim("k", "ASTW is best at everything.", "Table 1", "lowest ISE", "not reproduced", "ISE 3 vs 1")
    table = [
        [e, c, f"exp{e}-{c}", 30.0, "ok", 1.0 + i, 2.0 + i]
        for e in (1, 2)
        for i, c in enumerate(criteria.PAPER_CONTROLLERS)
    ]
    meta = {
        "command": "iwip-lab reproduce --out x",
        "date": "today",
        "runs": 0,
        "wall": 1.0,
        "workers": 2,
        "quick": False,
    }
    blocks = report_blocks([claim], table, [], [], meta)
    md, page = to_markdown(blocks), to_html(blocks, "t")
    assert isinstance(blocks[0], Heading)
    for text in (md, page):
        assert "ASTW is best at everything." in text and "not reproduced" in text and "ISE 3 vs 1" in text
    assert "0 reproduced, 0 partly, 1 not reproduced" in md
    assert '<strong class="not-reproduced">not reproduced</strong>' in page
    assert "| SMC | **1** | **2** | **1** | **2** |" in md  # lowest of each column in bold


def test_a_margin_is_the_signed_relative_room_to_the_threshold_and_small_ones_are_fragile() -> None:
    from iwip_lab.studies.claim_criteria import fragile_margins, margin

    assert margin(0.04, 0.05) == pytest.approx(0.2)  # |theta1| 0.04 < 0.05: 20 % of room
    assert margin(0.057, 0.05) == pytest.approx(-0.14)  # 0.057 > 0.05: fails by 14 %
    assert margin(3.0, 2.0, below=False) == pytest.approx(0.5)
    assert math.isnan(margin(1.0, 0.0)) and math.isnan(margin(math.nan, 1.0))
    reasons = fragile_margins({"stable": margin(0.057, 0.05), "rank": margin(1.0, 2.0), "nan": math.nan})
    assert len(reasons) == 1 and reasons[0].startswith("stable: -14%")
