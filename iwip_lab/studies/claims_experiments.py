"""The paper's claims about its experiments on the testbed (Table 1, Figs. 8-9), each checked by a small
function with a stated criterion (see :mod:`iwip_lab.studies.claim_criteria`). Every comparison among
controllers first checks that each controller it compares balanced (:func:`~iwip_lab.studies.claim_criteria.balanced`):
a fallen or diverged controller never ranks, and a condition that needs it does not hold."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from iwip_lab.studies.claim_criteria import (
    PAPER_CONTROLLERS,
    PUSH_BASELINE,
    PUSH_WINDOW,
    SETTLING_TEXT,
    Balance,
    Claim,
    Conditions,
    Results,
    balanced,
    fallen_text,
    fmt_g,
    fmt_time,
    inf_if_none,
    margin,
    missing_claim,
    push_figures,
)
from iwip_lab.studies.sweep import STABLE_BAND, STABLE_WINDOW, RunOutcome, tail_max_abs
from sim_core.engine import layout as Lo
from sim_core.model.actuator import command_unit

BALANCED_TEXT = (
    f"a controller ranks only if it balanced (not diverged, |theta1| < {STABLE_BAND} rad over the last "
    f"{STABLE_WINDOW:g} s); a comparison that needs a fallen or diverged one does not hold"
)


def _have(exp: dict[str, RunOutcome]) -> bool:
    return all(c in exp for c in PAPER_CONTROLLERS)


def _balances(
    exp: dict[str, RunOutcome],
    conds: Conditions,
    numbers: dict[str, Any],
    prefix: str = "",
    names: Sequence[str] = PAPER_CONTROLLERS,
) -> dict[str, Balance]:
    """Each compared controller's :func:`balanced` over its last 2 s, recorded as an uncounted precondition."""
    out = {}
    for c in names:
        b = out[c] = balanced(exp[c])
        key = f"{prefix}balance_max_abs_theta1 {c}"
        numbers[key] = b.max_abs_theta1
        numbers[f"{prefix}balance_mean_abs_theta1 {c}"] = b.mean_abs_theta1
        conds.precondition(b, key, prefix)
    return out


def _ranked(vals: dict[str, float], bal: dict[str, Balance]) -> list[str]:
    """The balanced controllers, lowest figure first."""
    return sorted((c for c in vals if bal[c].balanced), key=vals.__getitem__)


def _claim(key: str, statement: str, source: str, criterion: str, conds: Conditions, evidence: str, **kw: Any) -> Claim:
    """The claim with ``conds``' verdict, margins, fragile reasons (but ``kw["skip"]``'s) and conditions."""
    return Claim(
        key,
        statement,
        source,
        criterion,
        conds.verdict(),
        evidence,
        kw.get("numbers", {}),
        kw.get("figures", ()),
        dict(conds.margins),
        conds.fragile(kw.get("skip", ())),
        dict(conds.items),
    )


def check_exp_table1(r: Results) -> Claim:
    """Table 1: the ASTW has the lowest ISE and IAE in both experiments."""
    statement = "In both experiments the ASTW has the lowest ISE and IAE of SMC, STW, RISE and ASTW."
    source = "Experiments 1 and 2, Table 1"
    criterion = (
        f"ISE (51) and IAE (52) of theta1 over each whole run; {BALANCED_TEXT} (the ASTW's lowest needs all four); "
        "the verdict counts the four conditions (ISE and IAE lowest, in each experiment)"
    )
    if not (_have(r.exp1) and _have(r.exp2)):
        return missing_claim(
            "exp-table1", statement, source, criterion, "the exp1-* and exp2-* runs of the four controllers"
        )
    conds = Conditions()
    parts = []
    numbers: dict[str, Any] = {}
    for name, exp in (("experiment 1", r.exp1), ("experiment 2", r.exp2)):
        bal = _balances(exp, conds, numbers, f"{name} ")
        for m in ("ise", "iae"):
            vals = {c: float(exp[c].metrics[m]) for c in PAPER_CONTROLLERS}
            numbers.update({f"{name} {m} {c}": v for c, v in vals.items()})
            order = _ranked(vals, bal)
            others = [c for c in order if c != "astw"]
            best_other = min(others, key=vals.__getitem__) if others else "astw"
            conds.compare(
                f"{name} {m.upper()}: ASTW lowest",
                vals["astw"],
                vals[best_other] if others else math.nan,
                list(bal.values()),
                (f"{name} {m} astw", f"{name} {m} {best_other}"),
            )
            rank = f"ASTW rank {order.index('astw') + 1}/{len(order)}" if "astw" in order else "ASTW not ranked"
            parts.append(
                f"{name} {m.upper()}: "
                + ", ".join(f"{c.upper()} {fmt_g(vals[c])}" for c in order)
                + f" ({rank})"
                + "".join(f", {c.upper()} {fmt_g(vals[c])} not ranked" for c in vals if not bal[c].balanced)
            )
        parts[-1] += fallen_text(list(bal.values()))
    return _claim(
        "exp-table1",
        statement,
        source,
        criterion,
        conds,
        "; ".join(parts),
        numbers=numbers,
        figures=("table1", "fig8", "fig9"),
    )


def check_exp1_convergence(r: Results) -> Claim:
    """Experiment 1: the ASTW converges faster than STW, SMC and RISE."""
    statement = "In experiment 1 the ASTW converges faster to the equilibrium than the STW, SMC and RISE."
    source = "Experiment 1, Fig. 8(a, c, e)"
    criterion = (
        f"{SETTLING_TEXT}: the ASTW's below each other controller's (never counts as infinite); {BALANCED_TEXT}; "
        "the verdict counts the three comparisons"
    )
    if not _have(r.exp1):
        return missing_claim("exp1-convergence", statement, source, criterion, "the exp1-* runs")
    conds = Conditions()
    numbers: dict[str, Any] = {}
    bal = _balances(r.exp1, conds, numbers)
    ts = {c: inf_if_none(r.exp1[c].metrics["settling_time"]) for c in PAPER_CONTROLLERS}
    for c in PAPER_CONTROLLERS:
        if c != "astw":
            conds.compare(
                f"ASTW settles before {c.upper()}",
                ts["astw"],
                ts[c],
                [bal["astw"], bal[c]],
                ("settling_time astw", f"settling_time {c}"),
            )
    numbers.update({f"settling_time {c}": ts[c] for c in PAPER_CONTROLLERS})
    numbers.update({f"tail_max_abs_theta1 {c}": r.exp1[c].tail_max_abs_theta1 for c in PAPER_CONTROLLERS})
    return _claim(
        "exp1-convergence",
        statement,
        source,
        criterion,
        conds,
        "settling time: "
        + ", ".join(f"{c.upper()} {fmt_time(ts[c])}" for c in PAPER_CONTROLLERS)
        + "; max |theta1| over the last 2 s (rad): "
        + ", ".join(f"{c.upper()} {fmt_g(r.exp1[c].tail_max_abs_theta1)}" for c in PAPER_CONTROLLERS)
        + fallen_text(list(bal.values())),
        numbers=numbers,
        figures=("fig8",),
    )


CONVERGED_QUOTE = "The convergence of state variables was established for all controllers."


def wheel_speeds(o: RunOutcome) -> tuple[float, float]:
    """Max |theta2_dot| (rad/s) over the run's last STABLE_WINDOW s and over the run before them."""
    log = o.log
    if log is None:
        raise ValueError(f"run {o.label} has no log (run it with keep_log=True)")
    n = max(1, round(STABLE_WINDOW / o.dt))
    before = np.abs(log[:-n, Lo.L_TH2D])
    return tail_max_abs(log, o.dt, Lo.L_TH2D, STABLE_WINDOW), float(np.max(before, initial=0.0))


def check_exp1_all_converge(r: Results) -> Claim:
    """Experiment 1: the state of every controller's run converged."""
    statement = "In experiment 1 the state variables converge for all controllers (SMC, STW, RISE and ASTW)."
    source = f'Experiment 1, Fig. 8(a, c, e): "{CONVERGED_QUOTE}"'
    criterion = (
        f"each of the four runs balanced (not diverged, |theta1| < {STABLE_BAND} rad over the last "
        f"{STABLE_WINDOW:g} s, so theta1 and its rate settled) and its wheel speed bounded (max |theta2_dot| over "
        f"the last {STABLE_WINDOW:g} s at most its max before: the wheel does not spin up); one condition, all "
        "four: holds or fails"
    )
    if not _have(r.exp1):
        return missing_claim("exp1-all-converge", statement, source, criterion, "the exp1-* runs")
    conds = Conditions()
    numbers: dict[str, Any] = {}
    bal = _balances(r.exp1, conds, numbers)
    each: list[tuple[bool, float]] = []
    parts, figures = [], []
    for c in PAPER_CONTROLLERS:
        tail, before = wheel_speeds(r.exp1[c])
        keys = (f"wheel_tail_max {c}", f"wheel_before_max {c}")
        numbers[keys[0]], numbers[keys[1]] = tail, before
        wheel_ok = math.isfinite(tail) and tail <= before
        m_wheel = margin(tail, before)
        conds.record(f"{c.upper()} wheel speed bounded", wheel_ok, m_wheel, keys, counts=False)
        ms = [m for m in (conds.margins[f"{c.upper()} balanced"], m_wheel) if not math.isnan(m)]
        each.append((bal[c].balanced and wheel_ok, min(ms, default=math.nan)))
        figures += [f"balance_max_abs_theta1 {c}", keys[0]]
        parts.append(
            f"{bal[c].describe()}; wheel max |theta2_dot| {fmt_g(tail)} rad/s over the last {STABLE_WINDOW:g} s "
            f"({fmt_g(before)} before)"
        )
    worst = [m for _, m in each if not math.isnan(m)]
    conds.record("every controller converged", all(h for h, _ in each), min(worst, default=math.nan), tuple(figures))
    failed = [c.upper() for c, (h, _) in zip(PAPER_CONTROLLERS, each, strict=True) if not h]
    head = f"not converged: {', '.join(failed)}" if failed else "all four converged"
    return _claim(
        "exp1-all-converge",
        statement,
        source,
        criterion,
        conds,
        head + "; " + "; ".join(parts),
        numbers=numbers,
        figures=("fig8",),
        skip=[f"{c.upper()} wheel speed bounded" for c in PAPER_CONTROLLERS],  # in "every controller converged"'s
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
        f"(the paper does not); {BALANCED_TEXT}."
    )
    if not _have(r.exp1):
        return missing_claim("exp1-chattering", statement, source, criterion, "the exp1-* runs")
    unit = command_unit(r.exp1["smc"].config)
    sets = [("testbed sensors", r.exp1)] + ([("ideal sensors", r.exp1_ideal)] if _have(r.exp1_ideal) else [])
    conds = Conditions()
    parts: list[str] = []
    numbers: dict[str, Any] = {}
    for name, exp in sets:
        tag = name.split()[0]
        bal = _balances(exp, conds, numbers, f"{tag} ", ("smc", "stw", "astw"))
        ch, ch_tau = _chatter(exp, "chattering_cmd"), _chatter(exp, "chattering")
        for c in ("stw", "astw"):
            conds.compare(
                f"{tag}: SMC chatters more than {c.upper()}",
                ch["smc"],
                ch[c],
                [bal["smc"], bal[c]],
                (f"chattering_cmd {tag} smc", f"chattering_cmd {tag} {c}"),
                below=False,
            )
        up = [c for c in bal if bal[c].balanced]
        parts.append(
            f"{name}: u_cmd "
            + ", ".join(f"{c.upper()} {fmt_g(ch[c])}" for c in PAPER_CONTROLLERS)
            + f" {unit}/s (most among the balanced: {max(up, key=ch.__getitem__).upper() if up else 'none'}); "
            + "applied tau "
            + ", ".join(f"{c.upper()} {fmt_g(ch_tau[c])}" for c in PAPER_CONTROLLERS)
            + " N m/s"
            + fallen_text(list(bal.values()))
        )
        numbers.update({f"chattering_cmd {tag} {c}": ch[c] for c in PAPER_CONTROLLERS})
        numbers.update({f"chattering_tau {tag} {c}": ch_tau[c] for c in PAPER_CONTROLLERS})
    if len(sets) == 1:
        parts.append("ideal-sensor runs missing: switching and noise amplification not told apart")
    return _claim(
        "exp1-chattering", statement, source, criterion, conds, "; ".join(parts), numbers=numbers, figures=("fig8",)
    )


def _push_metrics(r: Results) -> dict[str, dict[str, float]]:
    return {c: push_figures(r.exp2[c]) for c in PAPER_CONTROLLERS}


def _push_ok(r: Results) -> bool:
    return _have(r.exp2) and all(math.isfinite(float(r.exp2[c].config["push.t"])) for c in PAPER_CONTROLLERS)


PUSH_TEXT = (
    f"push response over [t_push, t_push + {PUSH_WINDOW:g} s], corrected for the error before the push: with b the "
    f"mean and s the RMS of theta1 - b over the {PUSH_BASELINE:g} s before it, corrected ISE = ISE of theta1 - b "
    "minus s^2 times the window's length, corrected peak = max |theta1 - b| (raw figures shown); a controller ranks "
    f"only if it balanced (|theta1| < {STABLE_BAND} rad) over the {STABLE_WINDOW:g} s before the push and over the "
    f"run's last {STABLE_WINDOW:g} s, and was not diverged: the correction cannot reward a pendulum lying near the "
    "bottom"
)


def _push_line(pm: dict[str, dict[str, float]], key: str, unit: str, order: Sequence[str]) -> str:
    return (
        ", ".join(f"{c.upper()} {fmt_g(pm[c][key + '_corrected'])} (raw {fmt_g(pm[c][key])})" for c in order)
        + f" {unit}"
    )


def _push_balances(
    r: Results, conds: Conditions, numbers: dict[str, Any], names: Sequence[str] = PAPER_CONTROLLERS
) -> dict[str, list[Balance]]:
    """Each compared controller's balance before the push and at the run's end (both preconditions)."""
    out: dict[str, list[Balance]] = {}
    for c in names:
        o = r.exp2[c]
        out[c] = [balanced(o, until=float(o.config["push.t"])), balanced(o)]
        for b, tag in zip(out[c], ("before push", "end"), strict=True):
            key = f"balance_max_abs_theta1 {tag} {c}"
            numbers[key] = b.max_abs_theta1
            numbers[f"balance_mean_abs_theta1 {tag} {c}"] = b.mean_abs_theta1
            conds.precondition(b, key)
    return out


def _push_fallen(bal: dict[str, list[Balance]]) -> str:
    return fallen_text([b for c in PAPER_CONTROLLERS for b in bal[c]])


def _push_numbers(pm: dict[str, dict[str, float]], names: Sequence[str]) -> dict[str, float]:
    return {
        **{f"push_ise_corrected {c}": pm[c]["ise_corrected"] for c in names},
        **{f"push_ise {c}": pm[c]["ise"] for c in names},
        **{f"push_peak_corrected {c}": pm[c]["peak_corrected"] for c in names},
        **{f"push_peak {c}": pm[c]["peak"] for c in names},
        **{f"push_baseline_mean {c}": pm[c]["baseline_mean"] for c in names},
    }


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
    conds = Conditions()
    numbers: dict[str, Any] = {}
    bal = _push_balances(r, conds, numbers)
    pm = _push_metrics(r)
    ise = {c: pm[c]["ise_corrected"] for c in PAPER_CONTROLLERS}
    for a in ("astw", "stw"):
        for b in ("rise", "smc"):
            conds.compare(
                f"{a.upper()} corrected push ISE below {b.upper()}'s",
                ise[a],
                ise[b],
                bal[a] + bal[b],
                (f"push_ise_corrected {a}", f"push_ise_corrected {b}"),
            )
    up = {c: all(b.balanced for b in bal[c]) for c in PAPER_CONTROLLERS}
    ranked = sorted((c for c in PAPER_CONTROLLERS if up[c]), key=ise.__getitem__)
    down = [c for c in PAPER_CONTROLLERS if not up[c]]
    w = pm["astw"]
    return _claim(
        "exp2-push",
        statement,
        source,
        criterion,
        conds,
        f"over [{w['t_push']:g}, {w['t_push'] + w['window']:g}] s, corrected ISE: "
        + (_push_line(pm, "ise", "rad^2 s", ranked) if ranked else "no controller ranks")
        + (f" (not ranked: {_push_line(pm, 'ise', 'rad^2 s', down)})" if down else "")
        + "; corrected peak |theta1|: "
        + _push_line(pm, "peak", "rad", PAPER_CONTROLLERS)
        + _push_fallen(bal),
        numbers={**numbers, **_push_numbers(pm, PAPER_CONTROLLERS)},
        figures=("fig9",),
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
    conds = Conditions()
    numbers: dict[str, Any] = {}
    pair = ("astw", "stw")
    bal = _push_balances(r, conds, numbers, pair)
    pm = _push_metrics(r)
    for key, what in (("ise_corrected", "corrected push ISE"), ("peak_corrected", "corrected push peak")):
        conds.compare(
            f"ASTW {what} below STW's",
            pm["astw"][key],
            pm["stw"][key],
            bal["astw"] + bal["stw"],
            (f"push_{key} astw", f"push_{key} stw"),
        )
    return _claim(
        "exp2-astw-vs-stw",
        statement,
        source,
        criterion,
        conds,
        "push window, corrected ISE: "
        + _push_line(pm, "ise", "rad^2 s", pair)
        + "; corrected peak |theta1|: "
        + _push_line(pm, "peak", "rad", pair)
        + fallen_text([b for c in pair for b in bal[c]]),
        numbers={**numbers, **_push_numbers(pm, pair)},
        figures=("fig9",),
    )


EXPERIMENT_CHECKS = (
    check_exp_table1,
    check_exp1_convergence,
    check_exp1_all_converge,
    check_exp1_chattering,
    check_exp2_push,
    check_exp2_astw_vs_stw,
)
"""The experiment claims' checks, in the paper's order (the last of ``claims.CHECKS``; rerun per seed)."""
