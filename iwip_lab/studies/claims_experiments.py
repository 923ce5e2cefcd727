"""The paper's claims about its experiments on the testbed (Table 1, Figs. 8-9), each checked by a small
function with a stated criterion (see :mod:`iwip_lab.studies.claim_criteria`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from iwip_lab.studies.claim_criteria import (
    PAPER_CONTROLLERS,
    PUSH_BASELINE,
    PUSH_WINDOW,
    SETTLING_TEXT,
    Claim,
    Results,
    fmt_g,
    fmt_time,
    inf_if_none,
    missing_claim,
    push_figures,
    verdict_of,
)
from iwip_lab.studies.sweep import RunOutcome
from sim_core.model.actuator import command_unit


def _have(exp: dict[str, RunOutcome]) -> bool:
    return all(c in exp for c in PAPER_CONTROLLERS)


def check_exp_table1(r: Results) -> Claim:
    """Table 1: the ASTW has the lowest ISE and IAE in both experiments."""
    statement = "In both experiments the ASTW has the lowest ISE and IAE of SMC, STW, RISE and ASTW."
    source = "Experiments 1 and 2, Table 1"
    criterion = "ISE (51) and IAE (52) of theta1 over each whole run; the verdict counts the four conditions (ISE and IAE lowest, in each experiment)"
    if not (_have(r.exp1) and _have(r.exp2)):
        return missing_claim(
            "exp-table1", statement, source, criterion, "the exp1-* and exp2-* runs of the four controllers"
        )
    conds = []
    parts = []
    numbers: dict[str, Any] = {}
    for name, exp in (("experiment 1", r.exp1), ("experiment 2", r.exp2)):
        for m in ("ise", "iae"):
            vals = {c: float(exp[c].metrics[m]) for c in PAPER_CONTROLLERS}
            order = sorted(vals, key=vals.__getitem__)
            conds.append(order[0] == "astw")
            parts.append(
                f"{name} {m.upper()}: "
                + ", ".join(f"{c.upper()} {fmt_g(vals[c])}" for c in order)
                + f" (ASTW rank {order.index('astw') + 1}/4)"
            )
            numbers.update({f"{name} {m} {c}": v for c, v in vals.items()})
    return Claim(
        "exp-table1",
        statement,
        source,
        criterion,
        verdict_of(sum(conds), 4),
        "; ".join(parts),
        numbers,
        ("table1", "fig8", "fig9"),
    )


def check_exp1_convergence(r: Results) -> Claim:
    """Experiment 1: the ASTW converges faster than STW, SMC and RISE."""
    statement = "In experiment 1 the ASTW converges faster to the equilibrium than the STW, SMC and RISE."
    source = "Experiment 1, Fig. 8(a, c, e)"
    criterion = (
        f"{SETTLING_TEXT}: the ASTW's below each other controller's (never counts as infinite); the verdict counts "
        "the three comparisons"
    )
    if not _have(r.exp1):
        return missing_claim("exp1-convergence", statement, source, criterion, "the exp1-* runs")
    ts = {c: inf_if_none(r.exp1[c].metrics["settling_time"]) for c in PAPER_CONTROLLERS}
    conds = [ts["astw"] < ts[c] for c in PAPER_CONTROLLERS if c != "astw"]
    return Claim(
        "exp1-convergence",
        statement,
        source,
        criterion,
        verdict_of(sum(conds), 3),
        "settling time: "
        + ", ".join(f"{c.upper()} {fmt_time(ts[c])}" for c in PAPER_CONTROLLERS)
        + "; max |theta1| over the last 2 s (rad): "
        + ", ".join(f"{c.upper()} {fmt_g(r.exp1[c].tail_max_abs_theta1)}" for c in PAPER_CONTROLLERS),
        {
            **{f"settling_time {c}": ts[c] for c in PAPER_CONTROLLERS},
            **{f"tail_max_abs_theta1 {c}": r.exp1[c].tail_max_abs_theta1 for c in PAPER_CONTROLLERS},
        },
        ("fig8",),
    )


def _chatter(exp: dict[str, RunOutcome], key: str) -> dict[str, float]:
    return {c: float(exp[c].metrics[key]) for c in PAPER_CONTROLLERS}


def check_exp1_chattering(r: Results) -> Claim:
    """Experiment 1: the SMC chatters more than the STW and the ASTW (testbed and ideal sensors)."""
    statement = "More chattering is observed for the SMC than for the STW and the ASTW."
    source = "Experiment 1, Fig. 8(f)"
    criterion = (
        "chattering index of the controller's output u_cmd (total variation per second: N m/s, V/s when it "
        "commands the motor voltage): the SMC's above the STW's and above the ASTW's, with the testbed's sensors "
        "and again on the same runs with ideal sensors; the verdict counts the four conditions (two if the "
        "ideal-sensor runs are missing). With ideal sensors it is the law's own switching; testbed minus ideal is "
        "the sensor noise the law amplifies. The applied torque's index is shown; RISE is shown, not compared "
        "(the paper does not)."
    )
    if not _have(r.exp1):
        return missing_claim("exp1-chattering", statement, source, criterion, "the exp1-* runs")
    unit = command_unit(r.exp1["smc"].config)
    sets = [("testbed sensors", r.exp1)] + ([("ideal sensors", r.exp1_ideal)] if _have(r.exp1_ideal) else [])
    conds: list[bool] = []
    parts: list[str] = []
    numbers: dict[str, Any] = {}
    for name, exp in sets:
        ch, ch_tau = _chatter(exp, "chattering_cmd"), _chatter(exp, "chattering")
        conds += [ch["smc"] > ch["stw"], ch["smc"] > ch["astw"]]
        parts.append(
            f"{name}: u_cmd "
            + ", ".join(f"{c.upper()} {fmt_g(ch[c])}" for c in PAPER_CONTROLLERS)
            + f" {unit}/s (most: {max(ch, key=ch.__getitem__).upper()}); applied tau "
            + ", ".join(f"{c.upper()} {fmt_g(ch_tau[c])}" for c in PAPER_CONTROLLERS)
            + " N m/s"
        )
        tag = name.split()[0]
        numbers.update({f"chattering_cmd {tag} {c}": ch[c] for c in PAPER_CONTROLLERS})
        numbers.update({f"chattering_tau {tag} {c}": ch_tau[c] for c in PAPER_CONTROLLERS})
    if len(sets) == 1:
        parts.append("ideal-sensor runs missing: switching and noise amplification not told apart")
    return Claim(
        "exp1-chattering",
        statement,
        source,
        criterion,
        verdict_of(sum(conds), len(conds)),
        "; ".join(parts),
        numbers,
        ("fig8",),
    )


def _push_metrics(r: Results) -> dict[str, dict[str, float]]:
    return {c: push_figures(r.exp2[c]) for c in PAPER_CONTROLLERS}


def _push_ok(r: Results) -> bool:
    return _have(r.exp2) and all(math.isfinite(float(r.exp2[c].config["push.t"])) for c in PAPER_CONTROLLERS)


PUSH_TEXT = (
    f"push response over [t_push, t_push + {PUSH_WINDOW:g} s], corrected for the error before the push: with b the "
    f"mean and s the RMS of theta1 - b over the {PUSH_BASELINE:g} s before it, corrected ISE = ISE of theta1 - b "
    "minus s^2 times the window's length, corrected peak = max |theta1 - b| (raw figures shown)"
)


def _push_line(pm: dict[str, dict[str, float]], key: str, unit: str, order: Sequence[str]) -> str:
    return (
        ", ".join(f"{c.upper()} {fmt_g(pm[c][key + '_corrected'])} (raw {fmt_g(pm[c][key])})" for c in order)
        + f" {unit}"
    )


def check_exp2_push(r: Results) -> Claim:
    """Experiment 2: ASTW and STW react better to the push than RISE and SMC."""
    statement = "The ASTW and STW react better to the punctual push than the RISE and SMC."
    source = "Experiment 2, Fig. 9"
    criterion = (
        f"{PUSH_TEXT}; the corrected ISE of each of ASTW and STW below each of RISE and SMC; the verdict counts the "
        "four comparisons"
    )
    if not _push_ok(r):
        return missing_claim("exp2-push", statement, source, criterion, "exp2-* runs with a push")
    pm = _push_metrics(r)
    ise = {c: pm[c]["ise_corrected"] for c in PAPER_CONTROLLERS}
    conds = [ise[a] < ise[b] for a in ("astw", "stw") for b in ("rise", "smc")]
    w = pm["astw"]
    return Claim(
        "exp2-push",
        statement,
        source,
        criterion,
        verdict_of(sum(conds), 4),
        f"over [{w['t_push']:g}, {w['t_push'] + w['window']:g}] s, corrected ISE: "
        + _push_line(pm, "ise", "rad^2 s", sorted(ise, key=ise.__getitem__))
        + "; corrected peak |theta1|: "
        + _push_line(pm, "peak", "rad", PAPER_CONTROLLERS),
        {
            **{f"push_ise_corrected {c}": ise[c] for c in PAPER_CONTROLLERS},
            **{f"push_ise {c}": pm[c]["ise"] for c in PAPER_CONTROLLERS},
            **{f"push_peak_corrected {c}": pm[c]["peak_corrected"] for c in PAPER_CONTROLLERS},
            **{f"push_peak {c}": pm[c]["peak"] for c in PAPER_CONTROLLERS},
            **{f"push_baseline_mean {c}": pm[c]["baseline_mean"] for c in PAPER_CONTROLLERS},
        },
        ("fig9",),
    )


def check_exp2_astw_vs_stw(r: Results) -> Claim:
    """Experiment 2: the ASTW compensates the push better than the STW (which oscillates more)."""
    statement = "The push is better compensated by the ASTW; more oscillations are observed with the STW."
    source = "Experiment 2, Fig. 9"
    criterion = (
        f"{PUSH_TEXT}; the ASTW's corrected ISE and corrected peak below the STW's. Both: reproduced; one: partly."
    )
    if not _push_ok(r):
        return missing_claim("exp2-astw-vs-stw", statement, source, criterion, "exp2-* runs with a push")
    pm = _push_metrics(r)
    a, s = pm["astw"], pm["stw"]
    conds = [a["ise_corrected"] < s["ise_corrected"], a["peak_corrected"] < s["peak_corrected"]]
    pair = ("astw", "stw")
    return Claim(
        "exp2-astw-vs-stw",
        statement,
        source,
        criterion,
        verdict_of(sum(conds), 2),
        "push window, corrected ISE: "
        + _push_line(pm, "ise", "rad^2 s", pair)
        + "; corrected peak |theta1|: "
        + _push_line(pm, "peak", "rad", pair),
        {
            **{f"push_ise_corrected {c}": pm[c]["ise_corrected"] for c in pair},
            **{f"push_ise {c}": pm[c]["ise"] for c in pair},
            **{f"push_peak_corrected {c}": pm[c]["peak_corrected"] for c in pair},
            **{f"push_peak {c}": pm[c]["peak"] for c in pair},
        },
        ("fig9",),
    )
