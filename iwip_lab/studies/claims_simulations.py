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
    fragile_margins,
    inf_if_none,
    k1_bounded,
    k1_bounded_margin,
    margin,
    missing_claim,
    reaching_time,
    short_label,
    stable_margin,
    tail_peak_tau,
    transient_end,
    unstable_margin,
    verdict_of,
    window_metrics,
    with_variant,
)
from iwip_lab.studies.sweep import STABLE_BAND, RunOutcome
from sim_core import metrics as metrics_mod
from sim_core.engine import layout as Lo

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
    margins = {"stable": stable_margin(o), "torque to zero": margin(tail_tau, TAU_ZERO_FRACTION * peak)}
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
        margins,
        fragile_margins(margins),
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
    others = min(x.metrics["ise"] for x in r.s1_case1 if x is not o)
    margins = {"stable (105, 57)": stable_margin(o), "lowest ISE": margin(o.metrics["ise"], others)}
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
        margins,
        fragile_margins(margins),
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
    margins = {
        **{f"stable {short_label(x)}": stable_margin(x) for x in (a, b)},
        **{f"{short_label(x)} in the two lowest ISE": _top2_margin(x, r.s1_case2) for x in (a, b)},
    }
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
        margins,
        fragile_margins(margins),
    )


def _top2_margin(x: RunOutcome, runs: list[RunOutcome]) -> float:
    """Margin of "x has one of the two lowest ISE": x's ISE against the second lowest of the others'."""
    others = sorted(o.metrics["ise"] for o in runs if o is not x)
    return margin(x.metrics["ise"], others[1]) if len(others) >= 2 else math.inf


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
    margins = {f"not stable {short_label(x)}": unstable_margin(x) for x in (a, b)}
    return Claim(
        "s1-unstable-mu-eps",
        statement,
        source,
        criterion,
        verdict_of(int(not a.stable) + int(not b.stable), 2),
        evidence,
        {f"{short_label(x)}: tail_max_abs_theta1": x.tail_max_abs_theta1 for x in (a, b)},
        ("fig4",),
        margins,
        fragile_margins(margins),
    )


# ---------------------------------------------------------------------- scenario 2

S2_200_STATEMENT = "The ASTW compensates additive uncertainties of 200 % on I and m0, with bounded estimated gains."
S2_200_CRITERION = (
    f"the 200 % run is stable ({STABLE_TEXT}) and k1 is bounded (finite, its maximum over the last quarter "
    "of the run at most its maximum before). Both: reproduced; stable with k1 still growing: partly."
)


def _levels(outs: list[RunOutcome]) -> list[tuple[float, RunOutcome]]:
    return sorted(((float(o.config["uncertainty.dI"]), o) for o in outs), key=lambda p: p[0])


def run_length(outs: list[RunOutcome]) -> str:
    """The runs' length, "10 s" (the longest of them)."""
    return f"{max(o.t_end for o in outs):.3g} s"


def _length_variant(check: Any, base: list[RunOutcome], long: list[RunOutcome]) -> Claim:
    """``check`` on ``base``, and on ``long`` (the same runs, twice as long) when there are any."""
    claim = check(base)
    if not base or not long:
        return claim
    a, b = run_length(base), run_length(long)
    return with_variant(claim, check(long), a, b, f"changes with run length ({a} vs {b})")


def s2_200_verdict(o: RunOutcome) -> Verdict:
    """Claim 5's verdict on one 200 % run: stable and k1 bounded (reproduced), stable only (partly)."""
    return ("reproduced" if k1_bounded(o) else "partly") if o.stable else "not reproduced"


def check_s2_200(r: Results) -> Claim:
    """Scenario 2: 200 % on I and m0 is compensated with bounded gains (at the run's length and twice it)."""
    return _length_variant(_s2_200, r.s2, r.s2_long)


def _s2_200(outs: list[RunOutcome]) -> Claim:
    source = "Scenario 2, Fig. 5"
    o = find(outs, uncertainty__dI=200.0, uncertainty__dm0=200.0)
    if o is None:
        return missing_claim("s2-200", S2_200_STATEMENT, source, S2_200_CRITERION, "the 200 % run of sim-s2")
    bounded = k1_bounded(o)
    per_level = "; ".join(
        f"{lvl:g} %: {'stable' if x.stable else 'not stable'} (max |theta1| last 2 s {fmt_g(x.tail_max_abs_theta1)} rad, "
        f"peak k1 {fmt_g(x.metrics['peak_k1'])}, k1 {'bounded' if k1_bounded(x) else 'still growing'})"
        for lvl, x in _levels(outs)
    )
    margins = {"stable": stable_margin(o), "k1 bounded": k1_bounded_margin(o)}
    return Claim(
        "s2-200",
        S2_200_STATEMENT,
        source,
        S2_200_CRITERION,
        s2_200_verdict(o),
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
        margins,
        fragile_margins(margins),
    )


def check_s2_reaching(r: Results) -> Claim:
    """Scenario 2: the reaching time grows with the uncertainty (at the run's length and twice it)."""
    return _length_variant(_s2_reaching, r.s2, r.s2_long)


def _s2_reaching(outs: list[RunOutcome]) -> Claim:
    statement = "If the uncertainty increases, the reaching time also increases."
    source = "Scenario 2, Fig. 5"
    criterion = (
        f"reaching time = first time after which |sigma| < {REACH_BAND} rad to the end. Every level reaches and the "
        "times do not decrease with the level (and grow overall): reproduced; at least two levels reach, in order, "
        "and the higher levels never do: partly; otherwise not reproduced. Margins: each reaching time against the "
        "run's end, each time against the previous level's."
    )
    levels = _levels(outs)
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
    margins = {f"{lvl:g} % reaches": margin(t, o.t_end) for (lvl, o), t in zip(levels, times, strict=True)}
    for (la, _), (lb, _), ta, tb in zip(levels, levels[1:], times, times[1:], strict=False):
        if math.isfinite(ta) and math.isfinite(tb):
            margins[f"{lb:g} % not before {la:g} %"] = margin(tb, ta, below=False)
    return Claim(
        "s2-reaching",
        statement,
        source,
        criterion,
        verdict,
        evidence,
        {f"{lvl:g} %": t for (lvl, _), t in zip(levels, times, strict=True)},
        ("fig5",),
        margins,
        fragile_margins(margins),
    )


# ---------------------------------------------------------------------- scenario 3

S3_STATEMENT = "The ASTW compensates the state- and time-dependent disturbance D(z2, t) better than the STW."
S3_CRITERION = (
    f"over the window [t_w, t_end] after the initial transient, t_w = the later of the two runs' first time at "
    f"which |theta1| < {STABLE_BAND} rad holds for {TRANSIENT_HOLD:g} s (the swing from pi/2 is over; the whole "
    "run's ISE is dominated by it, not by D): (1-3) the ASTW's ISE, IAE and max |theta1| are below the STW's; "
    "(4) the ASTW's gains are not overestimated (the paper: the ASTW 'guarantees a nonoverestimation of the control "
    "gains k1 and k2'): k1 bounded, its maximum over the last quarter of the run at most its maximum before; "
    "(5) chattering (the super-twisting's 'minimizing the effect of chattering', the gain adaptation's purpose): "
    "the ASTW's torque total variation per second over the window at most the STW's. The verdict counts the five "
    "conditions; a run whose transient never ends fails (1-3) and is judged on its whole run for (5). Peak and "
    "final k1, saturated time and peak |tau| are reported, not conditions (the simulations' actuator is ideal, "
    "tau_max = inf, and the paper states no torque bound for Scenario 3)."
)


def check_s3_rejection(r: Results) -> Claim:
    """Scenario 3: the ASTW rejects D(z2, t) better than the STW, with gains and effort not overestimated,
    at the preset's sample time and (when run) at a finer one."""
    a, s = r.s3.get("astw"), r.s3.get("stw")
    if a is None or s is None:
        return missing_claim(
            "s3-rejection", S3_STATEMENT, "Scenario 3, Fig. 6", S3_CRITERION, "sim-s3-astw and sim-s3-stw"
        )
    claim = s3_pair_claim(a, s)
    fa, fs = r.s3_fine.get("astw"), r.s3_fine.get("stw")
    if fa is None or fs is None:
        return claim
    base, fine = f"dt = {a.dt * 1e3:g} ms", f"dt = {fa.dt * 1e3:g} ms"
    return with_variant(claim, s3_pair_claim(fa, fs), base, fine, "changes with dt")


def s3_effort(o: RunOutcome, t0: float, t1: float) -> dict[str, float]:
    """Gains and effort of a scenario-3 run: peak and final k1 (whole run), saturated time (s, whole run),
    torque total variation per second (N m/s) and peak |tau| (N m) over [t0, t1) s and over the whole run."""
    w = window_metrics(o, t0, t1)
    final_k1 = float(o.log[-1, Lo.L_K1]) if o.log is not None and o.log.shape[0] else math.nan
    return {
        "peak_k1": float(o.metrics["peak_k1"]) if o.metrics["peak_k1"] is not None else math.nan,
        "final_k1": final_k1,
        "saturated_time": float(o.metrics["saturated_time"]),
        "torque_tv": float(w["chattering"]),
        "torque_tv_whole": float(o.metrics["chattering"]),
        "peak_tau": float(w["peak_tau"]),
        "peak_tau_whole": float(o.metrics["peak_tau"]),
    }


def s3_pair_claim(a: RunOutcome, s: RunOutcome) -> Claim:
    """Scenario 3's five conditions on one ASTW run and one STW run."""
    ends = {"astw": transient_end(a), "stw": transient_end(s)}
    t_end = min(a.t_end, s.t_end)
    numbers: dict[str, Any] = {
        "dt": a.dt,
        "transient_end_astw": inf_if_none(ends["astw"]),
        "transient_end_stw": inf_if_none(ends["stw"]),
        "ise_whole_astw": a.metrics["ise"],
        "ise_whole_stw": s.metrics["ise"],
    }
    margins: dict[str, float] = {}
    if ends["astw"] is None or ends["stw"] is None:
        t_w = 0.0
        conds = [ends["astw"] is not None] * 3
        text = "; ".join(
            f"{c.upper()}: transient " + ("never ends" if t is None else f"ends at {t:.3g} s") for c, t in ends.items()
        )
    else:
        t_w = max(ends["astw"], ends["stw"])
        wa, ws = window_metrics(a, t_w, t_end), window_metrics(s, t_w, t_end)
        conds = [wa[k] < ws[k] for k in ("ise", "iae", "max_abs_theta1")]
        for k in ("ise", "iae", "max_abs_theta1"):
            numbers.update({f"{k}_astw": wa[k], f"{k}_stw": ws[k]})
            margins[f"{k} below the STW's"] = margin(wa[k], ws[k])
        numbers["t_w"] = t_w
        text = (
            f"transient ends ASTW {ends['astw']:.3g} s, STW {ends['stw']:.3g} s; over [{t_w:.3g}, {t_end:g}] s: ISE "
            f"ASTW {fmt_g(wa['ise'])} vs STW {fmt_g(ws['ise'])} rad^2 s, IAE {fmt_g(wa['iae'])} vs {fmt_g(ws['iae'])} "
            f"rad s, max |theta1| {fmt_g(wa['max_abs_theta1'])} vs {fmt_g(ws['max_abs_theta1'])} rad"
        )
    ea, es = s3_effort(a, t_w, t_end), s3_effort(s, t_w, t_end)
    numbers.update({f"{k}_{c}": v for c, e in (("astw", ea), ("stw", es)) for k, v in e.items()})
    conds += [k1_bounded(a), ea["torque_tv"] <= es["torque_tv"]]
    margins["ASTW k1 bounded"] = k1_bounded_margin(a)
    margins["torque TV at most the STW's"] = margin(ea["torque_tv"], es["torque_tv"])
    effort = (
        f"ASTW k1 peak {fmt_g(ea['peak_k1'])}, final {fmt_g(ea['final_k1'])} "
        f"({'bounded' if conds[3] else 'still growing'}; STW k1 {fmt_g(es['peak_k1'])}); torque TV over "
        f"[{t_w:.3g}, {t_end:g}] s ASTW {fmt_g(ea['torque_tv'])} vs STW {fmt_g(es['torque_tv'])} N m/s; peak |tau| "
        f"ASTW {fmt_g(ea['peak_tau_whole'])} vs STW {fmt_g(es['peak_tau_whole'])} N m; saturated "
        f"{ea['saturated_time']:.3g} s and {es['saturated_time']:.3g} s"
    )
    whole = f"whole-run ISE ASTW {fmt_g(a.metrics['ise'])} vs STW {fmt_g(s.metrics['ise'])} rad^2 s, not a condition"
    return Claim(
        "s3-rejection",
        S3_STATEMENT,
        "Scenario 3, Fig. 6",
        S3_CRITERION,
        verdict_of(sum(conds), 5),
        f"{text}; {effort} ({whole})",
        numbers,
        ("fig6",),
        margins,
        fragile_margins(margins),
    )
