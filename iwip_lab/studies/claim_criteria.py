"""What a claim of the paper is, the runs its check reads, and the criteria and measurements the checks share.

Every check reads finished runs (:class:`~iwip_lab.studies.sweep.RunOutcome` with their logs) and
returns a :class:`Claim` whose verdict is computed from the numbers it reports:
"reproduced" (every condition of the criterion holds), "partly" (some do), "not reproduced"
(none do), or "not checked" (the presets lack a run the check needs). Nothing here is a
verdict written in advance.

Shared criteria (SI units):

- *stable*: the run did not diverge and |theta1| < 0.05 rad over its last 2 s
  (:data:`~iwip_lab.studies.sweep.STABLE_BAND`, :data:`~iwip_lab.studies.sweep.STABLE_WINDOW`);
- *balanced* (:func:`balanced`), the precondition of every comparison among controllers: the same
  band and window, over the run's last 2 s or the 2 s before a given time (the push); a fallen or
  diverged controller never ranks, and a condition that needs it does not hold;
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

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from iwip_lab.studies.sweep import STABLE_BAND, STABLE_WINDOW, RunOutcome, tail_max_abs
from sim_core import metrics as metrics_mod
from sim_core.engine import layout as Lo

Verdict = Literal["reproduced", "partly", "not reproduced", "not checked"]
REACH_BAND = 0.01  # rad
PUSH_WINDOW = metrics_mod.PUSH_WINDOW  # s
PUSH_BASELINE = metrics_mod.PUSH_BASELINE  # s
TRANSIENT_HOLD = 1.0  # s: scenario 3's initial transient ends when |theta1| < STABLE_BAND holds this long
TAU_ZERO_FRACTION = 0.01  # |tau| over the last 2 s below 1 % of its peak: "converged to zero"
PAPER_CONTROLLERS = ("smc", "stw", "rise", "astw")
FRAGILE_FRACTION = 0.2  # a condition within +-20 % of its threshold (or competitor) is fragile


@dataclass(frozen=True)
class Condition:
    """One condition of a claim: whether it holds, the keys of :attr:`Claim.numbers` it compares,
    and whether the verdict counts it (False: a precondition, a controller balanced)."""

    holds: bool
    figures: tuple[str, ...] = ()
    counts: bool = True

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"holds": self.holds, "figures": list(self.figures), "counts": self.counts}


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
    margins: dict[str, float] = field(default_factory=dict)
    """Per condition: its signed relative distance to its threshold (:func:`margin`); > 0 holds."""
    fragile: tuple[str, ...] = ()
    """Why the verdict is fragile (a margin within FRAGILE_FRACTION, a flip with the run's length,
    the sample time or the noise seed); empty: robust."""
    conditions: dict[str, Condition] = field(default_factory=dict)
    """The conditions the check evaluated, by name (those with ``counts`` make the verdict)."""

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form (non-finite floats as None)."""
        nums = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.numbers.items()}
        margins = {k: (v if math.isfinite(v) else None) for k, v in self.margins.items()}
        return {
            "key": self.key,
            "statement": self.statement,
            "source": self.source,
            "criterion": self.criterion,
            "verdict": self.verdict,
            "evidence": self.evidence,
            "numbers": nums,
            "figures": list(self.figures),
            "margins": margins,
            "fragile": list(self.fragile),
            "conditions": {k: v.to_json() for k, v in self.conditions.items()},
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
    s3_fine: dict[str, RunOutcome] = field(default_factory=dict)  # scenario 3 at a finer sample time
    s2_long: list[RunOutcome] = field(default_factory=list)  # scenario 2 at twice the run's length
    s2_family: list[RunOutcome] = field(default_factory=list)  # 200 % on plants with Remark 7's Theta
    s2_family_long: list[RunOutcome] = field(default_factory=list)  # the same at twice the run's length


def verdict_of(passed: int, total: int) -> Verdict:
    """All conditions hold: reproduced; some: partly; none: not reproduced."""
    if total == 0:
        return "not checked"
    if passed == total:
        return "reproduced"
    return "partly" if passed > 0 else "not reproduced"


def margin(value: float, threshold: float, *, below: bool = True) -> float:
    """Signed relative distance of ``value`` to ``threshold`` (a band, or a competitor's figure):
    ``1 - value / threshold`` when the condition is ``value < threshold`` (``below``), else
    ``value / threshold - 1``; > 0 when it holds, 0.1 = 10 % of room. NaN when undefined."""
    if not (math.isfinite(threshold) and threshold != 0.0) or math.isnan(value):
        return math.nan
    ratio = value / threshold
    return 1.0 - ratio if below else ratio - 1.0


def fragile_margins(margins: dict[str, float], fraction: float = FRAGILE_FRACTION) -> tuple[str, ...]:
    """The reasons for fragility among ``margins``: each condition within ``fraction`` of its threshold."""
    return tuple(
        f"{name}: {m:+.0%} from its threshold" for name, m in margins.items() if math.isfinite(m) and abs(m) < fraction
    )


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


def fmt_g(x: float | None, digits: int = 3) -> str:
    """A number to ``digits`` significant digits, or "none"."""
    return f"{x:.{digits}g}" if x is not None else "none"


def fmt_time(x: float | None) -> str:
    """A time in s, or "never" (None or inf: the event did not happen in the run)."""
    return "never" if x is None or math.isinf(x) else f"{x:.3g} s"


def short_label(o: RunOutcome) -> str:
    """A run's label without its preset's name."""
    return o.label.split(": ", 1)[-1]


def missing_claim(key: str, statement: str, source: str, criterion: str, what: str) -> Claim:
    """The claim, "not checked": the presets lack ``what``, a run its check needs."""
    return Claim(key, statement, source, criterion, "not checked", f"the presets lack {what}")


STABLE_TEXT = f"stable = not diverged and |theta1| < {STABLE_BAND} rad over the last {STABLE_WINDOW:g} s"
SETTLING_TEXT = (
    f"settling time = the first time after which |theta1| < {metrics_mod.SETTLING_BAND} rad holds to the end of "
    f"the run, for at least {metrics_mod.SETTLING_DWELL:g} s (never otherwise)"
)


def inf_if_none(x: float | None) -> float:
    """A time in s, inf for None (the event never happened)."""
    return math.inf if x is None else float(x)


# ---------------------------------------------------------------------- preconditions and conditions


@dataclass(frozen=True)
class Balance:
    """Whether a run kept the pendulum up over a window: not diverged and max |theta1| < ``band``."""

    controller: str
    balanced: bool
    diverged: bool
    max_abs_theta1: float  # rad, over the window
    mean_abs_theta1: float  # rad, over the window
    band: float  # rad
    window: float  # s
    until: float | None  # s: the window's end (None: the run's end)
    saturated: float = 0.0  # the fraction of the whole run the actuator spent saturated (reported, not judged)

    def where(self) -> str:
        """The window in words."""
        return (
            f"the last {self.window:g} s"
            if self.until is None
            else f"the {self.window:g} s before t = {self.until:g} s"
        )

    def describe(self) -> str:
        """E.g. "STW fell: mean |theta1| 3.08 rad over the last 2 s (max 3.85 rad, band 0.05 rad)", with
        "; saturated 96 % of the run" when the actuator saturated at all (balanced is not effortless)."""
        who = self.controller.upper()
        if self.diverged:
            return f"{who} diverged"
        state = "balanced" if self.balanced else "fell"
        text = (
            f"{who} {state}: mean |theta1| {self.mean_abs_theta1:.3g} rad over {self.where()} "
            f"(max {self.max_abs_theta1:.3g} rad, band {self.band:g} rad)"
        )
        return text + (f"; saturated {100 * self.saturated:.2g} % of the run" if self.saturated > 0 else "")


def balanced(
    o: RunOutcome, until: float | None = None, band: float = STABLE_BAND, window: float = STABLE_WINDOW
) -> Balance:
    """Did the run keep |theta1| < ``band`` rad over ``window`` s (its last, or those before ``until`` s)?

    The lab's *stable* criterion (STABLE_BAND = 0.05 rad, STABLE_WINDOW = 2 s): 0.05 rad is about
    3 degrees, far above the testbed's noise and the balanced runs' residual oscillation (at most
    0.037 rad over the last 2 s of the experiments) and far below a pendulum lying near the bottom
    (about 3 rad); 2 s is several periods of every residual oscillation seen. A diverged run
    (status not "ok") never balanced.
    """
    log = _log(o)
    t = log[:, Lo.L_T]
    end = float(t[-1]) + o.dt if until is None else until
    rows = log[(t >= end - window - 1e-12) & (t < end - 1e-12), Lo.L_TH1] if t.size else log[:0, Lo.L_TH1]
    if rows.size == 0:
        rows = log[-1:, Lo.L_TH1]
    mags = np.abs(rows)
    finite = rows.size > 0 and bool(np.all(np.isfinite(mags)))
    peak = float(np.max(mags)) if finite else math.inf
    mean = float(np.mean(mags)) if finite else math.inf
    diverged = o.status != "ok"
    sat = o.metrics.get("saturated_time")
    saturated = float(sat) / o.t_end if sat is not None and o.t_end > 0 and math.isfinite(float(sat)) else 0.0
    return Balance(
        controller=o.controller,
        balanced=(not diverged) and peak < band,
        diverged=diverged,
        max_abs_theta1=peak,
        mean_abs_theta1=mean,
        band=band,
        window=window,
        until=until,
        saturated=saturated,
    )


def comparison_margin(value: float, threshold: float, *, below: bool = True) -> float:
    """:func:`margin`, with a competitor's infinite figure (it never settled) as full room: 1 when
    ``value`` is finite and below (or -1 above), NaN when both are infinite."""
    if math.isinf(threshold) and math.isfinite(value):
        return 1.0 if below else -1.0
    return margin(value, threshold, below=below)


@dataclass
class Conditions:
    """A check's conditions, its margins and its verdict, built up one condition at a time.

    A comparison names the controllers it needs: if one of them did not balance it does not hold
    and its margin is NaN (undefined: a fallen controller does not rank)."""

    items: dict[str, Condition] = field(default_factory=dict)
    margins: dict[str, float] = field(default_factory=dict)

    def precondition(self, b: Balance, figure: str, prefix: str = "") -> bool:
        """Record ``b`` (its margin: max |theta1| against the band), uncounted; True if balanced."""
        name = f"{prefix}{b.controller.upper()} balanced" + ("" if b.until is None else f" before t = {b.until:g} s")
        self.items[name] = Condition(b.balanced, (figure,), counts=False)
        self.margins[name] = margin(b.max_abs_theta1, b.band)
        return b.balanced

    def compare(
        self,
        name: str,
        value: float,
        threshold: float,
        needs: Sequence[Balance],
        figures: tuple[str, ...],
        *,
        below: bool = True,
    ) -> bool:
        """``value < threshold`` (``below``) or ``>``, held only if every controller of ``needs`` balanced."""
        up = all(b.balanced for b in needs)
        holds = up and (value < threshold if below else value > threshold)
        return self.record(name, holds, comparison_margin(value, threshold, below=below) if up else math.nan, figures)

    def record(
        self, name: str, holds: bool, margin_value: float, figures: tuple[str, ...], *, counts: bool = True
    ) -> bool:
        """Record a condition evaluated by the check itself; returns ``holds``."""
        self.items[name] = Condition(holds, figures, counts)
        self.margins[name] = margin_value
        return holds

    def verdict(self) -> Verdict:
        """:func:`verdict_of` the counted conditions."""
        counted = [c.holds for c in self.items.values() if c.counts]
        return verdict_of(sum(counted), len(counted))

    def fragile(self, skip: Sequence[str] = ()) -> tuple[str, ...]:
        """:func:`fragile_margins` of every condition's margin but ``skip``'s (those a counted
        condition's margin already folds in)."""
        return fragile_margins({k: m for k, m in self.margins.items() if k not in skip})


def fallen_text(balances: Sequence[Balance]) -> str:
    """ "; not ranked (fell or diverged): ..." for the controllers that did not balance, else ""."""
    down = [b.describe() for b in balances if not b.balanced]
    return "; not ranked (fell or diverged): " + "; ".join(down) if down else ""


# ---------------------------------------------------------------------- a verdict's robustness (simulations)


def stable_margin(o: RunOutcome) -> float:
    """Margin of "stable": 1 - max |theta1| over the last 2 s / STABLE_BAND; -inf for a diverged run."""
    return margin(o.tail_max_abs_theta1, STABLE_BAND) if o.status == "ok" else -math.inf


def unstable_margin(o: RunOutcome) -> float:
    """Margin of "not stable": max |theta1| over the last 2 s / STABLE_BAND - 1; +inf for a diverged run."""
    return margin(o.tail_max_abs_theta1, STABLE_BAND, below=False) if o.status == "ok" else math.inf


def k1_split(o: RunOutcome) -> tuple[float, float]:
    """k1's maximum before the last quarter of the run and over it (the criterion of :func:`k1_bounded`)."""
    k1 = _log(o)[:, Lo.L_K1]
    if k1.size < 4 or not np.all(np.isfinite(k1)):
        return math.nan, math.nan
    q = (3 * k1.size) // 4
    return float(np.max(k1[:q])), float(np.max(k1[q:]))


def k1_bounded_margin(o: RunOutcome) -> float:
    """Margin of "k1 bounded": 1 - (max k1 over the last quarter) / (max k1 before); -inf if not finite."""
    early, late = k1_split(o)
    return margin(late, early) if math.isfinite(early) else -math.inf


def with_variant(base: Claim, other: Claim, base_label: str, label: str, reason: str, *, brief: bool = False) -> Claim:
    """``base`` (its runs at ``base_label``) with the same check on other runs (at ``label``: a finer
    sample time, a longer run): ``other``'s numbers, margins and fragile reasons prefixed by ``label``,
    and the reason "``reason``: ..." when the two verdicts differ, or when they agree but a condition
    holds under one and fails under the other (margins of opposite signs). The verdict stays ``base``'s.
    ``brief``: the evidence gains only ``other``'s verdict (its numbers and margins are kept all the same)."""
    if base.verdict == "not checked" or other.verdict == "not checked":
        return base
    return replace(
        base,
        criterion=base.criterion + f" Checked at {base_label} (the verdict) and at {label}.",
        evidence=f"{base.evidence}. At {label}: {other.verdict}"
        if brief
        else f"at {base_label}: {base.evidence}. At {label}: {other.verdict}; {other.evidence}",
        numbers={**base.numbers, **{f"{label}: {k}": v for k, v in other.numbers.items()}},
        margins={**base.margins, **{f"{label}: {k}": v for k, v in other.margins.items()}},
        fragile=(
            *_flips(base, other, base_label, label, reason),
            *base.fragile,
            *(f"{label}: {f}" for f in other.fragile),
        ),
        conditions={**base.conditions, **{f"{label}: {k}": v for k, v in other.conditions.items()}},
    )


def _flips(base: Claim, other: Claim, base_label: str, label: str, reason: str) -> tuple[str, ...]:
    """The reason the two verdicts (or, the verdicts agreeing, some conditions) differ; empty if none."""
    shared = [k for k in base.margins if k in other.margins]
    flipped = [
        k
        for k in shared
        if (base.margins[k] > 0) != (other.margins[k] > 0) and not _nan(base.margins[k], other.margins[k])
    ]
    if other.verdict != base.verdict:
        return (f"{reason}: {base.verdict} at {base_label}, {other.verdict} at {label}",)
    if flipped:
        which = ", ".join(f"{k} ({'holds' if base.margins[k] > 0 else 'fails'} at {base_label})" for k in flipped)
        return (f"{reason}: verdict {base.verdict} at both, but conditions flip: {which}",)
    return ()


def _nan(*values: float) -> bool:
    return any(math.isnan(v) for v in values)
