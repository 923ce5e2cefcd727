"""The paper's claims about its simulations (scenarios 1-3, Figs. 3-6), each checked by a small function
with a stated criterion (see :mod:`iwip_lab.studies.claim_criteria`)."""

from __future__ import annotations

import itertools
import math
from typing import Any

from iwip_lab.studies.claim_criteria import (
    REACH_BAND,
    STABLE_TEXT,
    TAU_ZERO_FRACTION,
    TRANSIENT_HOLD,
    Claim,
    Results,
    Verdict,
    find,
    fmt_g,
    fmt_time,
    inf_if_none,
    k1_bounded,
    missing_claim,
    reaching_time,
    short_label,
    tail_peak_tau,
    transient_end,
    verdict_of,
    window_metrics,
)
from iwip_lab.studies.sweep import STABLE_BAND, RunOutcome
from sim_core import metrics as metrics_mod

# ---------------------------------------------------------------------- scenario 1


def check_s1_stabilises(r: Results) -> Claim:
    """Scenario 1 case 1: the ASTW with (105, 57) stabilises from pi/2; the torque goes to zero."""
    statement = (
        "The ASTW stabilises the IWIP from theta1(0) = pi/2 (omega1 = 105, gamma1 = 57) and the torque "
        "converges to zero once the equilibrium is reached."
    )
    source = "Scenario 1 case 1, Fig. 3"
    criterion = (
        f"{STABLE_TEXT}; and max |tau| over the last 2 s below {TAU_ZERO_FRACTION:.0%} of the peak |tau|. "
        "Both: reproduced; stable only: partly."
    )
    o = find(r.s1_case1, controller__astw__omega1=105.0, controller__astw__gamma1=57.0)
    if o is None:
        return missing_claim("s1-stabilises", statement, source, criterion, "the (105, 57) run of sim-s1-case1")
    tail_tau = tail_peak_tau(o)
    peak = float(o.metrics["peak_tau"])
    to_zero = tail_tau < TAU_ZERO_FRACTION * peak
    verdict: Verdict = ("reproduced" if to_zero else "partly") if o.stable else "not reproduced"
    return Claim(
        "s1-stabilises",
        statement,
        source,
        criterion,
        verdict,
        f"{o.status}; max |theta1| over the last 2 s = {fmt_g(o.tail_max_abs_theta1)} rad; settling time ({metrics_mod.SETTLING_BAND} rad, "
        f"{metrics_mod.SETTLING_DWELL:g} s dwell) "
        f"{fmt_time(o.metrics['settling_time'])}; peak |tau| {fmt_g(peak)} N m, max |tau| over the last 2 s {fmt_g(tail_tau)} N m",
        {
            "tail_max_abs_theta1": o.tail_max_abs_theta1,
            "settling_time": o.metrics["settling_time"],
            "peak_tau": peak,
            "tail_peak_tau": tail_tau,
        },
        ("fig3",),
    )


def check_s1_best_pair(r: Results) -> Claim:
    """Scenario 1 case 1: (105, 57) gives the best response of the pairs tried."""
    statement = "Of the (omega1, gamma1) pairs tried, (105, 57) gives the best response."
    source = "Scenario 1 case 1, Fig. 3"
    criterion = (
        f"the (105, 57) run is stable ({STABLE_TEXT}) and has the lowest ISE of the preset's pairs "
        "(the paper does not list its other pairs: the preset's are this lab's choice). Both: reproduced; one: partly."
    )
    o = find(r.s1_case1, controller__astw__omega1=105.0, controller__astw__gamma1=57.0)
    if o is None or len(r.s1_case1) < 2:
        return missing_claim("s1-best-pair", statement, source, criterion, "the pairs of sim-s1-case1")
    ranking = sorted(r.s1_case1, key=lambda x: x.metrics["ise"])
    best = ranking[0] is o
    verdict = verdict_of(int(o.stable) + int(best), 2)
    evidence = "ISE (rad^2 s): " + ", ".join(
        f"{short_label(x)} {fmt_g(x.metrics['ise'])}{'' if x.stable else ' (not stable)'}" for x in ranking
    )
    return Claim(
        "s1-best-pair",
        statement,
        source,
        criterion,
        verdict,
        evidence,
        {short_label(x): x.metrics["ise"] for x in ranking},
        ("fig3",),
    )


def check_s1_best_mu_eps(r: Results) -> Claim:
    """Scenario 1 case 2: (mu, eps) = (1e-3, 1e-2) and (1e-3, 1e-1) are the best."""
    statement = "(mu, eps) = (1e-3, 1e-2) and (1e-3, 1e-1) give the best results."
    source = "Scenario 1 case 2, Fig. 4"
    criterion = f"both runs stable ({STABLE_TEXT}) and theirs are the two lowest ISE of the case-2 runs; the verdict counts the four conditions"
    a = find(r.s1_case2, controller__astw__mu=1e-3, controller__astw__eps=1e-2)
    b = find(r.s1_case2, controller__astw__mu=1e-3, controller__astw__eps=1e-1)
    if a is None or b is None:
        return missing_claim("s1-best-mu-eps", statement, source, criterion, "the (1e-3, 1e-2) and (1e-3, 1e-1) runs")
    ranking = sorted(r.s1_case2, key=lambda x: x.metrics["ise"])
    top2 = ranking[:2]
    passed = int(a.stable) + int(b.stable) + int(a in top2) + int(b in top2)
    evidence = "ISE (rad^2 s): " + ", ".join(
        f"{short_label(x)} {fmt_g(x.metrics['ise'])}{'' if x.stable else ' (not stable)'}" for x in ranking
    )
    return Claim(
        "s1-best-mu-eps",
        statement,
        source,
        criterion,
        verdict_of(passed, 4),
        evidence,
        {short_label(x): x.metrics["ise"] for x in ranking},
        ("fig4",),
    )


def check_s1_unstable_mu_eps(r: Results) -> Claim:
    """Scenario 1 case 2: (5, 1) and (0.5, 1e-2) are unstable."""
    statement = "The system becomes unstable for (mu, eps) = (5, 1) and (0.5, 1e-2)."
    source = "Scenario 1 case 2, Fig. 4"
    criterion = f"each of the two runs is not stable ({STABLE_TEXT}). Both: reproduced; one: partly."
    a = find(r.s1_case2, controller__astw__mu=5.0, controller__astw__eps=1.0)
    b = find(r.s1_case2, controller__astw__mu=0.5, controller__astw__eps=1e-2)
    if a is None or b is None:
        return missing_claim("s1-unstable-mu-eps", statement, source, criterion, "the (5, 1) and (0.5, 1e-2) runs")
    evidence = "; ".join(
        f"{short_label(x)}: {x.status}, max |theta1| over the last 2 s = {fmt_g(x.tail_max_abs_theta1)} rad, "
        f"{'stable' if x.stable else 'not stable'}"
        for x in (a, b)
    )
    return Claim(
        "s1-unstable-mu-eps",
        statement,
        source,
        criterion,
        verdict_of(int(not a.stable) + int(not b.stable), 2),
        evidence,
        {f"{short_label(x)}: tail_max_abs_theta1": x.tail_max_abs_theta1 for x in (a, b)},
        ("fig4",),
    )


# ---------------------------------------------------------------------- scenario 2


def _levels(r: Results) -> list[tuple[float, RunOutcome]]:
    return sorted(((float(o.config["uncertainty.dI"]), o) for o in r.s2), key=lambda p: p[0])


def check_s2_200(r: Results) -> Claim:
    """Scenario 2: 200 % on I and m0 is compensated with bounded gains."""
    statement = "The ASTW compensates additive uncertainties of 200 % on I and m0, with bounded estimated gains."
    source = "Scenario 2, Fig. 5"
    criterion = (
        f"the 200 % run is stable ({STABLE_TEXT}) and k1 is bounded (finite, its maximum over the last quarter "
        "of the run at most its maximum before). Both: reproduced; stable with k1 still growing: partly."
    )
    o = find(r.s2, uncertainty__dI=200.0, uncertainty__dm0=200.0)
    if o is None:
        return missing_claim("s2-200", statement, source, criterion, "the 200 % run of sim-s2")
    bounded = k1_bounded(o)
    verdict: Verdict = ("reproduced" if bounded else "partly") if o.stable else "not reproduced"
    per_level = "; ".join(
        f"{lvl:g} %: {'stable' if x.stable else 'not stable'} (max |theta1| last 2 s {fmt_g(x.tail_max_abs_theta1)} rad, "
        f"peak k1 {fmt_g(x.metrics['peak_k1'])}, k1 {'bounded' if k1_bounded(x) else 'still growing'})"
        for lvl, x in _levels(r)
    )
    return Claim(
        "s2-200",
        statement,
        source,
        criterion,
        verdict,
        f"200 %: {o.status}, max |theta1| {fmt_g(o.metrics['max_abs_theta1'])} rad, ISE {fmt_g(o.metrics['ise'])} rad^2 s. "
        f"Per level: {per_level}",
        {
            "tail_max_abs_theta1": o.tail_max_abs_theta1,
            "max_abs_theta1": o.metrics["max_abs_theta1"],
            "peak_k1": o.metrics["peak_k1"],
            "k1_bounded": bounded,
            "stable": o.stable,
        },
        ("fig5",),
    )


def check_s2_reaching(r: Results) -> Claim:
    """Scenario 2: the reaching time grows with the uncertainty."""
    statement = "If the uncertainty increases, the reaching time also increases."
    source = "Scenario 2, Fig. 5"
    criterion = (
        f"reaching time = first time after which |sigma| < {REACH_BAND} rad to the end. Every level reaches and the "
        "times do not decrease with the level (and grow overall): reproduced; at least two levels reach, in order, "
        "and the higher levels never do: partly; otherwise not reproduced."
    )
    levels = _levels(r)
    if len(levels) < 2:
        return missing_claim("s2-reaching", statement, source, criterion, "two or more uncertainty levels in sim-s2")
    times = [reaching_time(o) for _, o in levels]
    reached = [t for t in times if math.isfinite(t)]
    ordered = all(b >= a for a, b in itertools.pairwise(reached))
    prefix = all(math.isfinite(t) for t in times[: len(reached)])  # the unreached are the highest levels
    if len(reached) == len(times) and ordered and times[-1] > times[0]:
        verdict: Verdict = "reproduced"
    elif len(reached) >= 2 and ordered and prefix:
        verdict = "partly"
    else:
        verdict = "not reproduced"
    evidence = "reaching time: " + ", ".join(
        f"{lvl:g} % {fmt_time(t)}" for (lvl, _), t in zip(levels, times, strict=True)
    )
    return Claim(
        "s2-reaching",
        statement,
        source,
        criterion,
        verdict,
        evidence,
        {f"{lvl:g} %": t for (lvl, _), t in zip(levels, times, strict=True)},
        ("fig5",),
    )


# ---------------------------------------------------------------------- scenario 3


def check_s3_rejection(r: Results) -> Claim:
    """Scenario 3: the ASTW rejects D(z2, t) better than the STW (judged after the initial transient)."""
    statement = "The ASTW compensates the state- and time-dependent disturbance D(z2, t) better than the STW."
    source = "Scenario 3, Fig. 6"
    criterion = (
        f"over the window [t_w, t_end] after the initial transient, t_w = the later of the two runs' first time at "
        f"which |theta1| < {STABLE_BAND} rad holds for {TRANSIENT_HOLD:g} s (the swing from pi/2 is over; the whole "
        "run's ISE is dominated by it, not by D): the ASTW's ISE, IAE and max |theta1| are below the STW's; the "
        "verdict counts the three conditions. A run whose transient never ends fails all three."
    )
    a, s = r.s3.get("astw"), r.s3.get("stw")
    if a is None or s is None:
        return missing_claim("s3-rejection", statement, source, criterion, "sim-s3-astw and sim-s3-stw")
    ends = {"astw": transient_end(a), "stw": transient_end(s)}
    whole = (
        f"for information, not a condition: whole-run ISE ASTW {fmt_g(a.metrics['ise'])} vs STW "
        f"{fmt_g(s.metrics['ise'])} rad^2 s"
    )
    numbers: dict[str, Any] = {
        "transient_end_astw": inf_if_none(ends["astw"]),
        "transient_end_stw": inf_if_none(ends["stw"]),
        "ise_whole_astw": a.metrics["ise"],
        "ise_whole_stw": s.metrics["ise"],
    }
    if ends["astw"] is None or ends["stw"] is None:
        passed = 3 if ends["astw"] is not None else 0
        evidence = "; ".join(
            f"{c.upper()}: transient " + ("never ends" if t is None else f"ends at {t:.3g} s") for c, t in ends.items()
        )
        return Claim(
            "s3-rejection",
            statement,
            source,
            criterion,
            verdict_of(passed, 3),
            f"{evidence}; {whole}",
            numbers,
            ("fig6",),
        )
    t_w = max(ends["astw"], ends["stw"])
    t_end = min(a.t_end, s.t_end)
    wa, ws = window_metrics(a, t_w, t_end), window_metrics(s, t_w, t_end)
    conds = [wa["ise"] < ws["ise"], wa["iae"] < ws["iae"], wa["max_abs_theta1"] < ws["max_abs_theta1"]]
    numbers.update(
        {
            "t_w": t_w,
            "ise_astw": wa["ise"],
            "ise_stw": ws["ise"],
            "iae_astw": wa["iae"],
            "iae_stw": ws["iae"],
            "max_abs_theta1_astw": wa["max_abs_theta1"],
            "max_abs_theta1_stw": ws["max_abs_theta1"],
        }
    )
    return Claim(
        "s3-rejection",
        statement,
        source,
        criterion,
        verdict_of(sum(conds), 3),
        f"transient ends ASTW {ends['astw']:.3g} s, STW {ends['stw']:.3g} s; over [{t_w:.3g}, {t_end:g}] s: ISE ASTW "
        f"{fmt_g(wa['ise'])} vs STW {fmt_g(ws['ise'])} rad^2 s, IAE {fmt_g(wa['iae'])} vs {fmt_g(ws['iae'])} rad s, max |theta1| "
        f"{fmt_g(wa['max_abs_theta1'])} vs {fmt_g(ws['max_abs_theta1'])} rad ({whole})",
        numbers,
        ("fig6",),
    )
