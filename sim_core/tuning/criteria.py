"""What "met" means at each of the paper's 8 steps: the criteria that turn a try's
configuration and metrics into a :class:`~sim_core.tuning.tries.Readout` (see
:mod:`sim_core.tuning.steps` for the rules step by step)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sim_core.model.plant import derive_plant
from sim_core.tuning.tries import (
    IWIP_FRAME,
    K_K1_0,
    K_KM,
    K_THETA,
    K_UPSILON,
    MIN_IMPROVEMENT,
    PATIENCE,
    SMALL,
    TAIL,
    A,
    Frame,
    Metrics,
    Readout,
    TryRecord,
    frame_of,
)
from sim_core.tuning.units import CHECK_UNITS, Q1_CHECKS, q1_unit


# ---------------------------------------------------------------- step 8's criteria
@dataclass(frozen=True)
class Satisfactory:
    """Step 8's "satisfactory behaviour", every limit inclusive.

    ISE and IAE are bounded by those of an exponential decay from the run's initial angle
    theta1(0) with time constant ``t_ref`` (ISE = theta1(0)^2 t_ref / 2, IAE = |theta1(0)|
    t_ref, with theta1(0) at least 0.01 rad). Settling and recovery are in ``SETTLE_BAND``.
    The chattering limit (total variation of tau per second) lies between this lab's STW
    (34 N m/s) and first-order SMC (159 N m/s) on experiment 1: less chattering than the
    SMC, as the paper reports.
    """

    settling_time: float = 5.0  # s: into SETTLE_BAND (0.02 rad) for good, before any push
    recovery_time: float = 3.0  # s: back in the band after the push (the paper's Fig. 9 zooms on 19-23 s)
    t_ref: float = 2.0  # s: time constant of the reference decay bounding ISE and IAE
    chattering: float = 50.0  # N m/s
    saturated_fraction: float = 0.01  # share of control steps at the voltage or torque limit

    def limits(self, theta1_0: float) -> dict[str, float]:
        """The limits for a run that starts at ``theta1_0`` (rad)."""
        a = max(abs(theta1_0), 0.01)
        return {
            "settling_time": self.settling_time,
            "recovery_time": self.recovery_time,
            "ise": a * a * self.t_ref / 2.0,
            "iae": a * self.t_ref,
            "chattering": self.chattering,
            "saturated_fraction": self.saturated_fraction,
        }

    def check(self, m: Metrics, frame: Frame = IWIP_FRAME) -> dict[str, dict[str, Any]]:
        """Each criterion: ``{value, limit, ok}`` (q1's limits in ``frame``'s unit)."""
        lim = self.limits(float(m.get("theta1_0", 0.0)))
        out: dict[str, dict[str, Any]] = {
            "diverged": {"value": bool(m.get("diverged")), "limit": False, "ok": not m.get("diverged")},
            "balanced": {
                "value": m.get("tail_max_abs_theta1"),
                "limit": frame.balanced,
                "ok": bool(m.get("balanced")),
            },
        }
        for key in ("settling_time", "recovery_time"):
            if key == "recovery_time" and not m.get("push_in_log"):
                continue
            v = m.get(key)
            out[key] = {"value": v, "limit": lim[key], "ok": v is not None and v <= lim[key]}
        for key in ("ise", "iae", "chattering", "saturated_fraction"):
            v = m.get(key)
            out[key] = {"value": v, "limit": lim[key], "ok": v is not None and v <= lim[key]}
        return out


SATISFACTORY = Satisfactory()


# ---------------------------------------------------------------- the criteria
History = Sequence[TryRecord]
Criterion = Callable[[Mapping[str, Any], Metrics | None, History], Readout]


def lemma1_values(config: Mapping[str, Any]) -> dict[str, float]:
    """Step 1: Theta = i2 I/(I + i2) (kg m^2) and the amplitude i2 m0 g/(I + i2) (N m) of
    Upsilon = i2 m0 g sin(theta1)/(I + i2), from the controller's model of the plant."""
    pp = derive_plant(dict(config))
    return {"I": pp.I, "i2": pp.i2, "m0": pp.m0, "g": pp.g, "Theta": pp.Theta, "Upsilon": pp.upsilon_gain}


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(abs(a), abs(b), 1e-300)


def criterion_step1(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
    """Met when the controller's Theta and Upsilon are Lemma 1's (null means "derived")."""
    v = lemma1_values(config)
    theta = config[K_THETA]
    ups = config[K_UPSILON]
    theta_used = v["Theta"] if theta is None else float(theta)
    ups_used = v["Upsilon"] if ups is None else float(ups)
    met = _close(theta_used, v["Theta"]) and _close(ups_used, v["Upsilon"])
    values = {
        **v,
        "Theta_formula": "Theta = i2 I / (I + i2)",
        "Upsilon_formula": "Upsilon = i2 m0 g sin(theta1) / (I + i2)",
        "Theta_set": theta_used,
        "Upsilon_set": ups_used,
    }
    text = (
        f"Lemma 1 with I = {v['I']:.6g} kg m^2, i2 = {v['i2']:.6g} kg m^2, m0 g = {v['m0'] * v['g']:.6g} N m: "
        f"Theta = {v['Theta']:.6g} kg m^2, Upsilon = {v['Upsilon']:.6g} sin(theta1) N m. "
    )
    text += (
        "The controller uses them."
        if met
        else f"The controller uses Theta = {theta_used:.6g}, Upsilon = {ups_used:.6g} sin(theta1): not Lemma 1's."
    )
    return Readout(1, met, values, text)


def criterion_step2(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
    """Met when k1(0) > 1 and km = 1."""
    k1_0, km = float(config[K_K1_0]), float(config[K_KM])
    ok_k1, ok_km = k1_0 > 1.0, km == 1.0
    text = f"k1(0) = {k1_0:.6g} ({'>' if ok_k1 else 'not >'} 1), km = {km:.6g} ({'=' if ok_km else 'not ='} 1)."
    return Readout(2, ok_k1 and ok_km, {"k1_0": k1_0, "km": km, "k1_0_gt_1": ok_k1, "km_eq_1": ok_km}, text)


def criterion_step3(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
    """Met when omega1, gamma1, eps and eta are positive and at most :data:`SMALL`'s values."""
    values: dict[str, Any] = {}
    bad = []
    for key, limit in SMALL.items():
        v = float(config[key])
        name = key.removeprefix(A)
        ok = 0.0 < v <= limit
        values[name] = v
        values[name + "_small_limit"] = limit
        if not ok:
            bad.append(f"{name} = {v:.6g} (small means 0 < {name} <= {limit:g})")
    limits = ", ".join(f"0 < {k.removeprefix(A)} = {float(config[k]):.6g} <= {lim:g}" for k, lim in SMALL.items())
    text = f"omega1, gamma1, eps and eta are small ({limits})." if not bad else "Not small: " + "; ".join(bad) + "."
    return Readout(3, not bad, values, text)


def _step_tries(history: History, step: int) -> list[TryRecord]:
    return [h for h in history if h.step == step and h.metrics is not None]


def criterion_step4(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
    """Met when the pendulum moves from its initial condition to the upright and stays up:
    before any push, |theta1| reaches half of |theta1(0)| and never exceeds twice it."""
    if m is None:
        return Readout(4, False, {}, "Needs a run.")
    theta = config[K_THETA]
    theta_used = lemma1_values(config)["Theta"] if theta is None else float(theta)
    trend = [
        {"Theta": h.values.get(K_THETA), "moved": bool(h.metrics and h.metrics.get("moved"))}
        for h in _step_tries(history, 4)
    ]
    trend.append({"Theta": theta_used, "moved": bool(m.get("moved"))})
    th0 = abs(float(m.get("theta1_0", 0.0)))
    lo, hi = m.get("min_abs_theta1_before_push"), m.get("max_abs_theta1_before_push")
    values = {
        "Theta": theta_used,
        "theta1_0": m.get("theta1_0"),
        "moved_at": m.get("moved_at"),
        "min_abs_theta1": lo,
        "max_abs_theta1": hi,
        "trend": trend,
    }
    if th0 <= 1e-6:
        return Readout(4, False, values, "The run starts at the upright: give init.theta1 a nonzero value.")
    if m.get("moved"):
        text = (
            f"With Theta = {theta_used:.6g} the pendulum moves from theta1(0) = {th0:.4g} rad to the upright "
            f"(|theta1| <= {0.5 * th0:.4g} rad at t = {m['moved_at']:.3f} s) and stays up (max |theta1| "
            f"{hi:.4g} <= {2 * th0:.4g} rad)."
        )
        return Readout(4, True, values, text)
    if lo is not None and lo <= 0.5 * th0:
        if hi is not None and hi > 2 * th0:
            why = f"it comes up (min |theta1| {lo:.4g} rad) but falls over (max |theta1| {hi:.4g} > {2 * th0:.4g} rad)"
        else:  # within both bounds, so the run must have diverged before any push
            why = (
                f"it comes up (min |theta1| {lo:.4g} rad, max {_fmt_num(hi)} rad) but the run diverged before any push"
            )
    else:
        why = f"|theta1| never gets below {0.5 * th0:.4g} rad (min {_fmt_num(lo)} rad)"
    text = f"With Theta = {theta_used:.6g} {why}: increase Theta."
    if len(trend) >= STEP4_REVISIT_AFTER:  # Theta alone does not do it: the steps before set what it acts on
        text += f" {len(trend)} tries have not moved it: revisit steps 2-3 (k1(0), km and the small gains)."
    return Readout(4, False, values, text)


def _fmt_num(v: Any) -> str:
    return "-" if v is None else f"{float(v):.4g}"


def admissible(m: Metrics, sat: Satisfactory = SATISFACTORY, frame: Frame = IWIP_FRAME) -> tuple[bool, str]:
    """Steps 5-7: a try counts only if balanced at the end (not diverged), within the
    chattering and saturation limits of step 8 (``frame``: the system's q1, for the text)."""
    if m.get("diverged"):
        return False, "diverged"
    if not m.get("balanced"):
        return False, f"not balanced over the last {TAIL:g} s (max |{frame.q1}| {m.get('tail_max_abs_theta1')})"
    if float(m.get("chattering", math.inf)) > sat.chattering:
        return False, f"chattering {m['chattering']:.4g} N m/s > {sat.chattering:g}"
    if float(m.get("saturated_fraction", 1.0)) > sat.saturated_fraction:
        return (
            False,
            f"saturated {100 * m['saturated_fraction']:.3g} % of the time > {100 * sat.saturated_fraction:g} %",
        )
    return True, "admissible"


def cost(m: Metrics, first: Metrics) -> float:
    """Steps 5-7's cost J = ISE/ISE_f + IAE/IAE_f + T_c/T_c,f, with T_c the convergence
    time (settling plus recovery after the push) and f the step's first try (J = 3 there)."""
    tiny = 1e-300
    return sum(float(m[k]) / max(float(first[k]), tiny) for k in ("ise", "iae", "convergence_time"))


@dataclass(frozen=True)
class Kept:
    """Steps 5-7's kept try, its J, and whether any raise paid to get there."""

    record: TryRecord
    cost: float
    raised: bool


def sweep_kept(tries: Sequence[TryRecord]) -> Kept | None:
    """Steps 5-7's kept try among ``tries`` (one step's, in order): the last admissible
    try that paid, i.e. the first admissible one or one that lowered J by at least
    ``MIN_IMPROVEMENT`` below the previous kept one. None if none is admissible."""
    if not tries or tries[0].metrics is None:
        return None
    first = tries[0].metrics
    kept: Kept | None = None
    for t in tries:
        if t.metrics is None or not admissible(t.metrics)[0]:
            continue
        j = cost(t.metrics, first)
        if kept is None:
            kept = Kept(t, j, False)
        elif j <= kept.cost * (1.0 - MIN_IMPROVEMENT):
            kept = Kept(t, j, True)
    return kept


STEP4_REVISIT_AFTER = (
    12  # step 4: tries without moving (a search's budget: Theta up to 2048x step 1's) before "go back"
)
REVISIT_AFTER = 3  # steps 5-7: tries in a row not admissible before any was, after which the readout says go back
REVISIT = "go back to step 4 and increase Theta until the pendulum moves and stays up (Search for me there)."
"""Steps 5-7's advice when the pendulum does not stay up with the values the step starts from."""


def _not_admissible(step: int, names: str, why: str, tries: int) -> str:
    """Steps 5-7's readout of a try not admissible before any was (the ``tries``-th of the step):
    raise further, and go back to step 4 from the first try or after :data:`REVISIT_AFTER`."""
    if tries == 1:  # the values the step starts from do not hold the pendulum up: say where to go
        return f"First try of step {step}, not admissible ({why}): raise {names}, or {REVISIT}"
    if tries >= REVISIT_AFTER:
        return f"Not admissible yet ({why}): raise {names} further; {tries} tries have not held it up: {REVISIT}"
    return f"Not admissible yet ({why}): raise {names} further."


def sweep_criterion(step: int, keys: tuple[str, ...]) -> Criterion:
    """The criterion of steps 5-7 (see :mod:`sim_core.tuning.steps`): met when raising no longer pays."""

    def criterion(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
        names = ", ".join(k.removeprefix(A) for k in keys)
        if m is None:
            return Readout(step, False, {}, "Needs a run.")
        earlier = _step_tries(history, step)
        first = earlier[0].metrics if earlier and earlier[0].metrics is not None else m
        ok, why = admissible(m, frame=frame_of(config))
        j = cost(m, first) if ok else None
        trend = []
        for h in earlier:
            assert h.metrics is not None
            trend.append(
                _trend_row(h.values, h.metrics, keys, cost(h.metrics, first) if admissible(h.metrics)[0] else None)
            )
        trend.append(_trend_row(config, m, keys, j))
        kept = sweep_kept(earlier)
        values: dict[str, Any] = {k.removeprefix(A): config[k] for k in keys}
        values.update(
            settling_time=m.get("settling_time"),
            recovery_time=m.get("recovery_time"),
            convergence_time=m.get("convergence_time"),
            ise=m.get("ise"),
            iae=m.get("iae"),
            chattering=m.get("chattering"),
            admissible=ok,
            cost=j,
            kept_cost=None if kept is None else kept.cost,
            keep=None if kept is None else {k: kept.record.values.get(k) for k in keys},
            trend=trend,
        )
        if not earlier and ok:
            return Readout(step, False, values, f"First try of step {step}: raise {names} to see the trend.")
        if kept is None:
            if not ok:
                return Readout(step, False, values, _not_admissible(step, names, why, len(earlier) + 1))
            values["keep"] = {k: config[k] for k in keys}
            return Readout(step, False, values, f"First admissible try (J = {j:.4g}): raise {names} further.")
        keep_text = _fmt_values({k: kept.record.values.get(k) for k in keys})
        if not ok:
            return Readout(step, True, values, f"This raise is not admissible ({why}): stop, keep {keep_text}.")
        assert j is not None
        gain = 1.0 - j / kept.cost
        change = f"{100 * gain:.1f} % better" if gain >= 0 else f"{-100 * gain:.1f} % worse"
        if gain >= MIN_IMPROVEMENT:
            values["keep"] = {k: config[k] for k in keys}
            text = f"J = {j:.4g} vs {kept.cost:.4g} kept ({change}): it pays, raise {names} further."
            return Readout(step, False, values, text)
        if not kept.raised:
            # raises of the same key(s) since the kept try (step 7 sweeps eps, then eta)
            base = kept.record.values

            def raised_keys(v: Mapping[str, Any]) -> set[str]:
                return {k for k in keys if v.get(k) != base.get(k)}

            mine = raised_keys(config)
            after = earlier[earlier.index(kept.record) + 1 :]
            idle = 1 + sum(1 for h in after if raised_keys(h.values) == mine)
            if idle < PATIENCE:
                text = (
                    f"J = {j:.4g} vs {kept.cost:.4g} kept ({change}): no raise has paid yet "
                    f"({100 * MIN_IMPROVEMENT:g} % better), raise {names} further."
                )
                return Readout(step, False, values, text)
            text = (
                f"J = {j:.4g} vs {kept.cost:.4g} kept ({change}): {idle} raises in a row have not paid: raising "
                f"{names} does not pay; keep {keep_text}."
            )
            return Readout(step, True, values, text)
        text = (
            f"J = {j:.4g} vs {kept.cost:.4g} kept ({change}; a raise pays from {100 * MIN_IMPROVEMENT:g} % "
            f"better): raising {names} no longer pays; keep {keep_text}."
        )
        return Readout(step, True, values, text)

    criterion.__doc__ = f"Step {step}: met when raising {', '.join(keys)} no longer lowers J by MIN_IMPROVEMENT."
    return criterion


def _trend_row(values: Mapping[str, Any], m: Metrics, keys: tuple[str, ...], j: float | None) -> dict[str, Any]:
    row: dict[str, Any] = {k.removeprefix(A): values.get(k) for k in keys}
    for key in ("settling_time", "recovery_time", "ise", "iae", "chattering"):
        row[key] = m.get(key)
    row["cost"] = j
    return row


def _fmt_values(values: Mapping[str, Any] | None) -> str:
    if not values:
        return "-"
    return ", ".join(
        f"{k.removeprefix(A)} = {v:.6g}" if isinstance(v, float) else f"{k.removeprefix(A)} = {v}"
        for k, v in values.items()
    )


STEP8_NAMES = {
    "balanced": "max |theta1| over the last 3 s",  # (another system's q1: :func:`_step8_name`)
    "settling_time": "settling time",
    "recovery_time": "recovery after the push",
    "ise": "ISE",
    "iae": "IAE",
    "chattering": "chattering",
}
"""Step 8's criteria in a student's words (their units: :data:`~sim_core.tuning.units.CHECK_UNITS`;
``saturated_fraction`` is written as a percentage)."""
GROW_WITH_KM = ("chattering", "saturated_fraction")
"""Step 8's criteria that a larger km makes worse: the torque's variation and the time at the
motor's limit grow with km (on exp2-astw chattering is about 19 N m/s per unit of km)."""


def _step8_name(key: str, frame: Frame) -> str:
    """Step 8's criterion ``key`` in a student's words, on ``frame``'s q1."""
    name = STEP8_NAMES.get(key, key.replace("_", " "))
    return name.replace("theta1", frame.q1) if key == "balanced" else name


def _step8_unit(key: str, frame: Frame) -> str:
    """The unit of step 8's criterion ``key``, q1's in ``frame``'s unit (:func:`units.q1_unit`)."""
    return q1_unit(CHECK_UNITS.get(key, ""), frame.unit) if key in Q1_CHECKS else CHECK_UNITS.get(key, "")


def _step8_failure(key: str, check: Mapping[str, Any], frame: Frame = IWIP_FRAME) -> str:
    """One failed criterion with its figure and limit, units included."""
    if key == "diverged":
        return "the run diverged"
    value, limit = check["value"], check["limit"]
    if key == "saturated_fraction":
        if value is None:
            return f"the time at the motor's limit: not known for this run yet (limit {100 * float(limit):g} %)"
        return f"saturated {100 * float(value):.3g} % of the time > {100 * float(limit):g} %"
    name, unit = _step8_name(key, frame), _step8_unit(key, frame)
    if value is None and key in ("settling_time", "recovery_time"):
        return f"{name}: never within the {frame.settle_band:g} {frame.unit} band (limit {_fmt_num(limit)} {unit})"
    if value is None:  # (a run too short to measure it, or a live run that has just begun)
        return f"{name}: not known for this run yet (limit {_fmt_num(limit)} {unit})"
    return f"{name} {_fmt_num(value)} {unit} > {_fmt_num(limit)} {unit}"


def _step8_advice(km: float, failed: Sequence[str], trend: Sequence[Mapping[str, Any]]) -> str:
    """What to try next at step 8 given the criteria failed at ``km`` and the step's tries so far
    (``trend`` rows with ``km`` and ``failed``): lower km when chattering or saturation fail (they
    grow with km), else increase it; between two tried km when one was too low and one too high."""
    too_high = [r["km"] for r in trend if any(k in GROW_WITH_KM for k in r["failed"])]
    too_low = [r["km"] for r in trend if r["failed"] and not any(k in GROW_WITH_KM for k in r["failed"])]
    if any(k in GROW_WITH_KM for k in failed):
        lower = [k for k in too_low if k < km]
        if lower:
            return (
                f"Try a km between {max(lower):.4g} (too little: {_fmt_values_short(trend, max(lower))}) and {km:.4g}."
            )
        return "Lower km: chattering and saturation grow with km."
    higher = [k for k in too_high if k > km]
    if higher:
        return f"Try a km between {km:.4g} and {min(higher):.4g} (too much: {_fmt_values_short(trend, min(higher))})."
    return "Increase km."


def _fmt_values_short(trend: Sequence[Mapping[str, Any]], km: float) -> str:
    """The criteria the try at ``km`` failed, by name."""
    row = next(r for r in trend if r["km"] == km)
    return ", ".join(STEP8_NAMES.get(k, k.replace("_", " ")) for k in row["failed"])


def criterion_step8(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
    """Met when every :class:`Satisfactory` criterion holds; otherwise names each failed one with
    its figure and says what to try (:func:`_step8_advice`)."""
    if m is None:
        return Readout(8, False, {}, "Needs a run.")
    frame = frame_of(config)
    checks = SATISFACTORY.check(m, frame)
    failed = [k for k, c in checks.items() if not c["ok"]]
    trend = []
    for h in [*_step_tries(history, 8), None]:
        hm = m if h is None else h.metrics
        assert hm is not None
        row = {"km": config[K_KM] if h is None else h.values.get(K_KM)}
        row.update({k: hm.get(k) for k in ("settling_time", "recovery_time", "ise", "iae", "chattering")})
        row["saturated_fraction"] = hm.get("saturated_fraction")
        row["failed"] = [k for k, c in SATISFACTORY.check(hm, frame).items() if not c["ok"]]
        row["met"] = not row["failed"]
        trend.append(row)
    values = {"km": config[K_KM], "checks": checks, "trend": trend}
    km = float(config[K_KM])
    if not failed:
        return Readout(8, True, values, f"Satisfactory with km = {km:.6g}: every criterion holds.")
    parts = "; ".join(_step8_failure(k, checks[k], frame) for k in failed)
    return Readout(
        8, False, values, f"Not satisfactory with km = {km:.6g}: {parts}. {_step8_advice(km, failed, trend)}"
    )
