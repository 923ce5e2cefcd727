"""The paper's claims, each checked by a small function with a stated criterion.

Every check reads finished runs (:class:`~iwip_lab.studies.sweep.RunOutcome` with their logs) and
returns a :class:`Claim` whose verdict is computed from the numbers it reports:
"reproduced" (every condition of the criterion holds), "partly" (some do), "not reproduced"
(none do), or "not checked" (the presets lack a run the check needs). Nothing here is a
verdict written in advance.

Shared criteria (SI units):

- *stable*: the run did not diverge and |theta1| < 0.05 rad over its last 2 s
  (:data:`~iwip_lab.studies.sweep.STABLE_BAND`, :data:`~iwip_lab.studies.sweep.STABLE_WINDOW`);
- *reaching time*: the first time after which |sigma| stays below 0.01 rad to the end;
- *k1 bounded*: k1 stays finite and stopped growing: its maximum over the last quarter of
  the run is at most its maximum before;
- *settling time*: the first time after which |theta1| stays below 0.01 rad to the end of
  the run, provided that lasts at least 1 s; otherwise never (:func:`sim_core.metrics.compute`,
  ``metrics.settling_band``, ``metrics.settling_dwell``);
- *chattering index*: total variation per second of the controller's output u_cmd (N m/s, or
  V/s when it commands the motor voltage) and of the applied torque, with the testbed's
  sensors and with ideal ones (:func:`sim_core.metrics.compute`): what the ideal-sensor run
  shows is the law's own switching, the rest is sensor noise the law amplifies;
- *push response*: ISE, IAE and peak |theta1| over [t_push, t_push + 3 s] (the paper zooms on
  [19, 23] s), raw and corrected for the error over the 1 s before the push
  (:func:`sim_core.metrics.push_response`); the corrected figures decide;
- *after the initial transient* (scenario 3): from the later of the two runs' first time at
  which |theta1| < 0.05 rad holds for 1 s (:func:`sim_core.metrics.hold_time`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from iwip_lab.studies.sweep import STABLE_BAND, STABLE_WINDOW, RunOutcome, tail_max_abs
from sim_core import metrics as metrics_mod
from sim_core.engine import layout as Lo
from sim_core.model.actuator import command_unit

Verdict = Literal["reproduced", "partly", "not reproduced", "not checked"]
REACH_BAND = 0.01  # rad
PUSH_WINDOW = metrics_mod.PUSH_WINDOW  # s
PUSH_BASELINE = metrics_mod.PUSH_BASELINE  # s
TRANSIENT_HOLD = 1.0  # s: scenario 3's initial transient ends when |theta1| < STABLE_BAND holds this long
TAU_ZERO_FRACTION = 0.01  # |tau| over the last 2 s below 1 % of its peak: "converged to zero"
PAPER_CONTROLLERS = ("smc", "stw", "rise", "astw")


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and what this lab finds."""

    key: str
    statement: str
    source: str
    criterion: str
    verdict: Verdict
    evidence: str
    numbers: dict[str, Any] = field(default_factory=dict)
    figures: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form (non-finite floats as None)."""
        nums = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.numbers.items()}
        return {
            "key": self.key,
            "statement": self.statement,
            "source": self.source,
            "criterion": self.criterion,
            "verdict": self.verdict,
            "evidence": self.evidence,
            "numbers": nums,
            "figures": list(self.figures),
        }


@dataclass
class Results:
    """The reproduction's runs by scenario: lists in variant order, dicts by controller."""

    s1_case1: list[RunOutcome]
    s1_case2: list[RunOutcome]
    s2: list[RunOutcome]
    s3: dict[str, RunOutcome]
    exp1: dict[str, RunOutcome]
    exp2: dict[str, RunOutcome]
    exp1_ideal: dict[str, RunOutcome] = field(default_factory=dict)  # experiment 1 with ideal sensors


def verdict_of(passed: int, total: int) -> Verdict:
    """All conditions hold: reproduced; some: partly; none: not reproduced."""
    if total == 0:
        return "not checked"
    if passed == total:
        return "reproduced"
    return "partly" if passed > 0 else "not reproduced"


# ---------------------------------------------------------------------- measurements


def _log(o: RunOutcome) -> np.ndarray:
    if o.log is None:
        raise ValueError(f"run {o.label} has no log (run it with keep_log=True)")
    return o.log


def reaching_time(o: RunOutcome, band: float = REACH_BAND) -> float:
    """First time (s) after which |sigma| < ``band`` to the end; inf if it never settles."""
    log = _log(o)
    outside = np.nonzero(~(np.abs(log[:, Lo.L_SIGMA]) < band))[0]
    if outside.size == 0:
        return float(log[0, Lo.L_T])
    if outside[-1] == log.shape[0] - 1 or o.status != "ok":
        return math.inf
    return float(log[outside[-1] + 1, Lo.L_T])


def k1_bounded(o: RunOutcome) -> bool:
    """k1 finite and its maximum over the last quarter of the run at most its maximum before."""
    k1 = _log(o)[:, Lo.L_K1]
    if k1.size < 4 or not np.all(np.isfinite(k1)):
        return False
    q = (3 * k1.size) // 4
    return bool(np.max(k1[q:]) <= np.max(k1[:q]))


def window_metrics(o: RunOutcome, t0: float, t1: float) -> dict[str, Any]:
    """:func:`sim_core.metrics.compute` over [t0, t1) s (the run's settling band and dwell)."""
    return metrics_mod.compute(_log(o), o.dt, window=(t0, t1), **metrics_mod.options(o.config))


def transient_end(o: RunOutcome) -> float | None:
    """End of the initial transient (s): first time |theta1| < STABLE_BAND holds for TRANSIENT_HOLD s."""
    log = _log(o)
    return metrics_mod.hold_time(log[:, Lo.L_T], log[:, Lo.L_TH1], o.dt, STABLE_BAND, TRANSIENT_HOLD)


def push_figures(o: RunOutcome) -> dict[str, float]:
    """:func:`sim_core.metrics.push_response` of the run's push (``push.t``)."""
    return metrics_mod.push_response(_log(o), o.dt, float(o.config["push.t"]), PUSH_WINDOW, PUSH_BASELINE)


def tail_peak_tau(o: RunOutcome) -> float:
    """Max |tau| (N m) over the last 2 s."""
    return tail_max_abs(_log(o), o.dt, Lo.L_TAU, STABLE_WINDOW)


def find(outcomes: Sequence[RunOutcome], **values: float) -> RunOutcome | None:
    """The first outcome whose configuration has these values (keys with '__' for '.')."""
    for o in outcomes:
        if all(_close(o.config.get(k.replace("__", ".")), v) for k, v in values.items()):
            return o
    return None


def _close(a: Any, b: float) -> bool:
    return isinstance(a, int | float) and math.isclose(float(a), b, rel_tol=1e-9, abs_tol=1e-15)


def _g(x: float | None, digits: int = 3) -> str:
    return f"{x:.{digits}g}" if x is not None else "none"


def _s(x: float | None) -> str:
    """A time in s, or "never" (None or inf: the event did not happen in the run)."""
    return "never" if x is None or math.isinf(x) else f"{x:.3g} s"


def _short(o: RunOutcome) -> str:
    """A run's label without its preset's name."""
    return o.label.split(": ", 1)[-1]


def _missing(key: str, statement: str, source: str, criterion: str, what: str) -> Claim:
    return Claim(key, statement, source, criterion, "not checked", f"the presets lack {what}")


STABLE_TEXT = f"stable = not diverged and |theta1| < {STABLE_BAND} rad over the last {STABLE_WINDOW:g} s"
SETTLING_TEXT = (
    f"settling time = the first time after which |theta1| < {metrics_mod.SETTLING_BAND} rad holds to the end of "
    f"the run, for at least {metrics_mod.SETTLING_DWELL:g} s (never otherwise)"
)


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
        return _missing("s1-stabilises", statement, source, criterion, "the (105, 57) run of sim-s1-case1")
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
        f"{o.status}; max |theta1| over the last 2 s = {_g(o.tail_max_abs_theta1)} rad; settling time ({metrics_mod.SETTLING_BAND} rad, "
        f"{metrics_mod.SETTLING_DWELL:g} s dwell) "
        f"{_s(o.metrics['settling_time'])}; peak |tau| {_g(peak)} N m, max |tau| over the last 2 s {_g(tail_tau)} N m",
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
        return _missing("s1-best-pair", statement, source, criterion, "the pairs of sim-s1-case1")
    ranking = sorted(r.s1_case1, key=lambda x: x.metrics["ise"])
    best = ranking[0] is o
    verdict = verdict_of(int(o.stable) + int(best), 2)
    evidence = "ISE (rad^2 s): " + ", ".join(
        f"{_short(x)} {_g(x.metrics['ise'])}{'' if x.stable else ' (not stable)'}" for x in ranking
    )
    return Claim(
        "s1-best-pair",
        statement,
        source,
        criterion,
        verdict,
        evidence,
        {_short(x): x.metrics["ise"] for x in ranking},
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
        return _missing("s1-best-mu-eps", statement, source, criterion, "the (1e-3, 1e-2) and (1e-3, 1e-1) runs")
    ranking = sorted(r.s1_case2, key=lambda x: x.metrics["ise"])
    top2 = ranking[:2]
    passed = int(a.stable) + int(b.stable) + int(a in top2) + int(b in top2)
    evidence = "ISE (rad^2 s): " + ", ".join(
        f"{_short(x)} {_g(x.metrics['ise'])}{'' if x.stable else ' (not stable)'}" for x in ranking
    )
    return Claim(
        "s1-best-mu-eps",
        statement,
        source,
        criterion,
        verdict_of(passed, 4),
        evidence,
        {_short(x): x.metrics["ise"] for x in ranking},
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
        return _missing("s1-unstable-mu-eps", statement, source, criterion, "the (5, 1) and (0.5, 1e-2) runs")
    evidence = "; ".join(
        f"{_short(x)}: {x.status}, max |theta1| over the last 2 s = {_g(x.tail_max_abs_theta1)} rad, "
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
        {f"{_short(x)}: tail_max_abs_theta1": x.tail_max_abs_theta1 for x in (a, b)},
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
        return _missing("s2-200", statement, source, criterion, "the 200 % run of sim-s2")
    bounded = k1_bounded(o)
    verdict: Verdict = ("reproduced" if bounded else "partly") if o.stable else "not reproduced"
    per_level = "; ".join(
        f"{lvl:g} %: {'stable' if x.stable else 'not stable'} (max |theta1| last 2 s {_g(x.tail_max_abs_theta1)} rad, "
        f"peak k1 {_g(x.metrics['peak_k1'])}, k1 {'bounded' if k1_bounded(x) else 'still growing'})"
        for lvl, x in _levels(r)
    )
    return Claim(
        "s2-200",
        statement,
        source,
        criterion,
        verdict,
        f"200 %: {o.status}, max |theta1| {_g(o.metrics['max_abs_theta1'])} rad, ISE {_g(o.metrics['ise'])} rad^2 s. "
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
        return _missing("s2-reaching", statement, source, criterion, "two or more uncertainty levels in sim-s2")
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
    evidence = "reaching time: " + ", ".join(f"{lvl:g} % {_s(t)}" for (lvl, _), t in zip(levels, times, strict=True))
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
        return _missing("s3-rejection", statement, source, criterion, "sim-s3-astw and sim-s3-stw")
    ends = {"astw": transient_end(a), "stw": transient_end(s)}
    whole = (
        f"for information, not a condition: whole-run ISE ASTW {_g(a.metrics['ise'])} vs STW "
        f"{_g(s.metrics['ise'])} rad^2 s"
    )
    numbers: dict[str, Any] = {
        "transient_end_astw": _inf(ends["astw"]),
        "transient_end_stw": _inf(ends["stw"]),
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
        f"{_g(wa['ise'])} vs STW {_g(ws['ise'])} rad^2 s, IAE {_g(wa['iae'])} vs {_g(ws['iae'])} rad s, max |theta1| "
        f"{_g(wa['max_abs_theta1'])} vs {_g(ws['max_abs_theta1'])} rad ({whole})",
        numbers,
        ("fig6",),
    )


# ---------------------------------------------------------------------- experiments


def _have(exp: dict[str, RunOutcome]) -> bool:
    return all(c in exp for c in PAPER_CONTROLLERS)


def check_exp_table1(r: Results) -> Claim:
    """Table 1: the ASTW has the lowest ISE and IAE in both experiments."""
    statement = "In both experiments the ASTW has the lowest ISE and IAE of SMC, STW, RISE and ASTW."
    source = "Experiments 1 and 2, Table 1"
    criterion = "ISE (51) and IAE (52) of theta1 over each whole run; the verdict counts the four conditions (ISE and IAE lowest, in each experiment)"
    if not (_have(r.exp1) and _have(r.exp2)):
        return _missing(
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
                + ", ".join(f"{c.upper()} {_g(vals[c])}" for c in order)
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
        return _missing("exp1-convergence", statement, source, criterion, "the exp1-* runs")
    ts = {c: _inf(r.exp1[c].metrics["settling_time"]) for c in PAPER_CONTROLLERS}
    conds = [ts["astw"] < ts[c] for c in PAPER_CONTROLLERS if c != "astw"]
    return Claim(
        "exp1-convergence",
        statement,
        source,
        criterion,
        verdict_of(sum(conds), 3),
        "settling time: "
        + ", ".join(f"{c.upper()} {_s(ts[c])}" for c in PAPER_CONTROLLERS)
        + "; max |theta1| over the last 2 s (rad): "
        + ", ".join(f"{c.upper()} {_g(r.exp1[c].tail_max_abs_theta1)}" for c in PAPER_CONTROLLERS),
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
        return _missing("exp1-chattering", statement, source, criterion, "the exp1-* runs")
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
            + ", ".join(f"{c.upper()} {_g(ch[c])}" for c in PAPER_CONTROLLERS)
            + f" {unit}/s (most: {max(ch, key=ch.__getitem__).upper()}); applied tau "
            + ", ".join(f"{c.upper()} {_g(ch_tau[c])}" for c in PAPER_CONTROLLERS)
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
    return ", ".join(f"{c.upper()} {_g(pm[c][key + '_corrected'])} (raw {_g(pm[c][key])})" for c in order) + f" {unit}"


def check_exp2_push(r: Results) -> Claim:
    """Experiment 2: ASTW and STW react better to the push than RISE and SMC."""
    statement = "The ASTW and STW react better to the punctual push than the RISE and SMC."
    source = "Experiment 2, Fig. 9"
    criterion = (
        f"{PUSH_TEXT}; the corrected ISE of each of ASTW and STW below each of RISE and SMC; the verdict counts the "
        "four comparisons"
    )
    if not _push_ok(r):
        return _missing("exp2-push", statement, source, criterion, "exp2-* runs with a push")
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
        return _missing("exp2-astw-vs-stw", statement, source, criterion, "exp2-* runs with a push")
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


def _inf(x: float | None) -> float:
    return math.inf if x is None else float(x)


CHECKS: tuple[Callable[[Results], Claim], ...] = (
    check_s1_stabilises,
    check_s1_best_pair,
    check_s1_best_mu_eps,
    check_s1_unstable_mu_eps,
    check_s2_200,
    check_s2_reaching,
    check_s3_rejection,
    check_exp_table1,
    check_exp1_convergence,
    check_exp1_chattering,
    check_exp2_push,
    check_exp2_astw_vs_stw,
)


def evaluate(r: Results) -> list[Claim]:
    """Every claim's check, in the paper's order."""
    return [check(r) for check in CHECKS]
