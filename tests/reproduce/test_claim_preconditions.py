"""The experiment claims' preconditions: a fallen or diverged controller never ranks (issue 29, items 1-2)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from iwip_lab.studies import claim_criteria as criteria
from iwip_lab.studies import claims
from iwip_lab.studies import claims_experiments as experiments
from iwip_lab.studies.sweep import RunOutcome
from sim_core import metrics as metrics_mod
from sim_core.engine import layout as Lo

from .synthetic import Signal, outcome, results

T_PUSH = 20.0


def run(controller: str, theta1: Signal, *, status: str = "ok", theta2_dot: Signal | None = None) -> RunOutcome:
    """A 24 s run at dt = 0.01 s with this theta1 (rad) and wheel speed (rad/s); u_cmd a square wave."""

    def square(t: np.ndarray) -> np.ndarray:
        return np.sign(np.sin(200.0 * t))

    return outcome(
        controller,
        {"push.t": T_PUSH},
        t_end=24.0,
        status=status,
        label=controller,
        theta1=theta1,
        theta2_dot=theta2_dot if theta2_dot is not None else (lambda t: 5.0 * np.exp(-t)),
        u_cmd=square,
        tau=square,
    )


def settles(a: float, rate: float = 2.0, bump: float = 0.0) -> Signal:
    """a exp(-rate t), plus ``bump`` rad on [20, 21) s (the push's response)."""
    return lambda t: a * np.exp(-rate * t) + bump * ((t >= T_PUSH) & (t < T_PUSH + 1.0))


def lying(t: np.ndarray) -> np.ndarray:
    """Fallen near the bottom (3.07 rad), swinging 0.3 rad before the push and 0.1 rad after it:
    its corrected push ISE (window minus the baseline's variance) is negative."""
    return 3.07 + np.where(t < T_PUSH, 0.3, 0.1) * np.sin(5.0 * t)


def exp2_with_fallen_stw() -> criteria.Results:
    return results(
        exp2={
            "astw": run("astw", settles(0.1, bump=0.01)),
            "stw": run("stw", lying),
            "rise": run("rise", settles(0.1, bump=0.05)),
            "smc": run("smc", settles(0.1, bump=0.04)),
        }
    )


def test_balanced_states_band_window_and_what_a_fallen_run_did() -> None:
    b = criteria.balanced(run("stw", lambda t: 3.07 + 0.0 * t))
    assert not b.balanced and b.mean_abs_theta1 == pytest.approx(3.07)
    assert b.describe().startswith("STW fell: mean |theta1| 3.07 rad over the last 2 s")
    assert (b.band, b.window) == (0.05, 2.0)  # the lab's STABLE_BAND and STABLE_WINDOW
    ok = criteria.balanced(run("astw", settles(1.0)))
    assert ok.balanced and ok.max_abs_theta1 < 1e-8
    assert not criteria.balanced(run("smc", settles(1.0), status="diverged")).balanced
    assert "SMC diverged" == criteria.balanced(run("smc", settles(1.0), status="diverged")).describe()
    # a window before a given time: up at t = 20 s, fallen at the end
    falls = run("rise", lambda t: np.where(t < 21.0, 0.0, 3.0))
    assert criteria.balanced(falls, until=T_PUSH).balanced and not criteria.balanced(falls).balanced
    # the band's edge: 0.049 rad balances, 0.051 rad does not
    assert criteria.balanced(run("smc", lambda t: 0.049 + 0 * t)).balanced
    assert not criteria.balanced(run("smc", lambda t: 0.051 + 0 * t)).balanced


def test_a_fallen_stw_with_the_lowest_corrected_push_ise_does_not_rank() -> None:
    r = exp2_with_fallen_stw()
    corrected = {}
    for c, o in r.exp2.items():
        assert o.log is not None
        corrected[c] = metrics_mod.push_response(o.log, 0.01, T_PUSH)["ise_corrected"]
    assert corrected["stw"] < 0.0 < min(v for c, v in corrected.items() if c != "stw")  # rewarded: lowest of all
    push = experiments.check_exp2_push(r)
    # today's criterion ranked it first and held all four; the STW's two comparisons now fail
    assert push.verdict == "partly"
    assert push.conditions["ASTW corrected push ISE below RISE's"].holds
    assert push.conditions["ASTW corrected push ISE below SMC's"].holds
    assert not push.conditions["STW corrected push ISE below RISE's"].holds
    assert not push.conditions["STW corrected push ISE below SMC's"].holds
    assert math.isnan(push.margins["STW corrected push ISE below SMC's"])
    assert not push.conditions["STW balanced"].holds and push.conditions["STW balanced before t = 20 s"].counts is False
    assert re.search(r"STW fell: mean \|theta1\| 3\.0\d rad over the last 2 s", push.evidence)
    ranked = push.evidence.split("corrected ISE: ", 1)[1].split(" (not ranked", 1)[0]
    assert not re.search(r"(?<!A)STW", ranked) and ranked.startswith("ASTW")
    duel = experiments.check_exp2_astw_vs_stw(r)
    assert duel.verdict == "not reproduced" and "STW fell" in duel.evidence  # today: "partly" (peak held)


def test_a_fall_after_the_push_or_before_it_both_stop_ranking() -> None:
    r = exp2_with_fallen_stw()
    r.exp2["stw"] = run("stw", lambda t: np.where(t < 21.0, 0.0, 3.0))  # up before, falls with the push
    assert experiments.check_exp2_push(r).verdict == "partly"
    r.exp2["stw"] = run("stw", lambda t: np.where(t < 19.5, 3.0, 0.0))  # lying before, balanced at the end
    claim = experiments.check_exp2_push(r)
    assert claim.verdict == "partly" and not claim.conditions["STW balanced before t = 20 s"].holds


def voltage_command_like() -> dict[str, RunOutcome]:
    """Experiment 1 as under ``voltage-command``: STW and RISE fall, SMC and ASTW settle."""
    return {
        "smc": run("smc", settles(0.1, rate=0.8)),
        "stw": run("stw", lambda t: np.minimum(0.1 * np.exp(t / 3.0), 3.9)),
        "rise": run("rise", lambda t: np.minimum(0.1 * np.exp(t / 4.0), 3.2)),
        "astw": run("astw", settles(0.1, rate=1.0)),
    }


def test_table1_and_convergence_do_not_rank_fallen_controllers() -> None:
    exp1 = voltage_command_like()
    balanced_exp = {c: run(c, settles(a)) for c, a in (("smc", 0.3), ("stw", 0.2), ("rise", 0.4), ("astw", 0.1))}
    table = experiments.check_exp_table1(results(exp1=exp1, exp2=balanced_exp))
    assert exp1["astw"].metrics["ise"] < min(exp1[c].metrics["ise"] for c in ("smc", "stw", "rise"))
    # today: ASTW lowest of the four in both experiments, "reproduced"; the fallen STW and RISE
    # make experiment 1's two conditions not hold
    assert table.verdict == "partly"
    assert not table.conditions["experiment 1 ISE: ASTW lowest"].holds
    assert table.conditions["experiment 2 IAE: ASTW lowest"].holds
    assert "ASTW rank 1/2" in table.evidence and "STW fell" in table.evidence and "RISE fell" in table.evidence
    conv = experiments.check_exp1_convergence(results(exp1=exp1))
    # today: never settling counts as infinite, and the ASTW "beats" the fallen ones: "reproduced"
    assert conv.verdict == "partly"
    assert conv.conditions["ASTW settles before SMC"].holds
    assert not conv.conditions["ASTW settles before STW"].holds


def test_chattering_needs_the_compared_controllers_balanced() -> None:
    exp1 = voltage_command_like()
    for c, amp in (("smc", 3.0), ("stw", 1.0), ("astw", 2.0)):
        log = exp1[c].log
        assert log is not None
        log[:, Lo.L["u_cmd"]] = amp * np.sign(np.sin(200.0 * log[:, Lo.L_T]))
        exp1[c].metrics.update(metrics_mod.compute(log, 0.01))
    claim = experiments.check_exp1_chattering(results(exp1=exp1))
    assert claim.conditions["testbed: SMC chatters more than ASTW"].holds
    assert not claim.conditions["testbed: SMC chatters more than STW"].holds  # it would today
    assert claim.verdict == "partly" and "RISE balanced" not in claim.conditions  # RISE is not compared


def test_the_convergence_for_all_claim_fails_when_one_controller_falls() -> None:
    up = {c: run(c, settles(0.1 * (i + 1))) for i, c in enumerate(criteria.PAPER_CONTROLLERS)}
    holds = experiments.check_exp1_all_converge(results(exp1=up))
    assert holds.verdict == "reproduced" and "all four converged" in holds.evidence
    assert holds.margins["every controller converged"] > 0.9  # |theta1| ~ 0 against the 0.05 rad band
    lying_spinning = voltage_command_like()
    # the fallen STW's wheel turns at 80 rad/s throughout: "bounded" by 0 %, yet the verdict is far from it
    lying_spinning["stw"] = run("stw", lambda t: 3.9 + 0 * t, theta2_dot=lambda t: 80.0 + 0 * t)
    fallen = experiments.check_exp1_all_converge(results(exp1=lying_spinning))
    assert fallen.verdict == "not reproduced"
    assert fallen.margins["STW wheel speed bounded"] == 0.0 and not fallen.fragile
    assert fallen.evidence.startswith("not converged: STW, RISE")
    assert fallen.margins["every controller converged"] < -50.0  # 3.9 rad against 0.05 rad
    # balanced, but the wheel spins up over the last 2 s: the state has not converged
    spins = dict(up, rise=run("rise", settles(0.1), theta2_dot=lambda t: np.where(t > 22.0, 50.0, 1.0)))
    claim = experiments.check_exp1_all_converge(results(exp1=spins))
    assert claim.verdict == "not reproduced" and not claim.conditions["RISE wheel speed bounded"].holds
    assert claims.CHECKS.index(experiments.check_exp1_all_converge) == (
        claims.CHECKS.index(experiments.check_exp1_convergence) + 1
    )


def test_every_condition_of_the_experiment_claims_has_its_margin() -> None:
    r = exp2_with_fallen_stw()
    r.exp1 = voltage_command_like()
    r.exp1_ideal = voltage_command_like()
    for check in claims.CHECKS[7:]:
        claim = check(r)
        assert claim.conditions and set(claim.margins) == set(claim.conditions), claim.key
    push = experiments.check_exp2_push(r)
    ise = {c: push.numbers[f"push_ise_corrected {c}"] for c in ("astw", "rise")}
    # a comparison's threshold is the competitor's figure
    assert push.margins["ASTW corrected push ISE below RISE's"] == pytest.approx(1.0 - ise["astw"] / ise["rise"])
    assert push.margins["STW balanced"] == pytest.approx(
        criteria.margin(push.numbers["balance_max_abs_theta1 end stw"], 0.05)
    )
    # a margin within 20 % is fragile: SMC's push ISE 0.04^2 against ASTW's 0.01^2 is not, a close pair is
    assert not any(f.startswith("ASTW corrected push ISE below SMC's") for f in push.fragile)
    r.exp2["smc"] = run("smc", settles(0.1, bump=0.0105))
    close = experiments.check_exp2_push(r)
    assert any(f.startswith("ASTW corrected push ISE below SMC's: +") for f in close.fragile)
