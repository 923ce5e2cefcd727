"""What a claim of the paper is, the runs its check reads, and the criteria and measurements the checks share.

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

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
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


def with_variant(base: Claim, other: Claim, base_label: str, label: str, reason: str) -> Claim:
    """``base`` (its runs at ``base_label``) with the same check on other runs (at ``label``: a finer
    sample time, a longer run): ``other``'s numbers, margins and fragile reasons prefixed by ``label``,
    and the reason "``reason``: ..." when the two verdicts differ, or when they agree but a condition
    holds under one and fails under the other (margins of opposite signs). The verdict stays ``base``'s."""
    if base.verdict == "not checked" or other.verdict == "not checked":
        return base
    return Claim(
        base.key,
        base.statement,
        base.source,
        base.criterion + f" Checked at {base_label} (the verdict) and at {label}.",
        base.verdict,
        f"at {base_label}: {base.evidence}. At {label}: {other.verdict}; {other.evidence}",
        {**base.numbers, **{f"{label}: {k}": v for k, v in other.numbers.items()}},
        base.figures,
        {**base.margins, **{f"{label}: {k}": v for k, v in other.margins.items()}},
        (*_flips(base, other, base_label, label, reason), *base.fragile, *(f"{label}: {f}" for f in other.fragile)),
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
