"""The paper's 8-step tuning algorithm for the ASTW (section "Parameters tuning"), as data.

Each :class:`TuningStep` carries its number, the paper's instruction verbatim, the
``controller.astw.*`` keys it unlocks (from the schema's ``tuning_steps``) and a criterion
that turns a run's metrics and configuration into a :class:`Readout` ``{met, values,
explanation}``. :class:`WizardState` is what a browser wizard walks through (current step,
values kept at each step, every try with its metrics) and serialises to JSON so a server
can persist it; :func:`preset_toml` exports the kept values as a preset that
:func:`sim_core.config.presets.load_preset` reads. The automatic tuner (``sim_core.tuning.autotune``)
drives the same steps and criteria on headless runs.

What "met" means, step by step (the thresholds are module constants or
:class:`Satisfactory` fields):

1. the controller's Theta and Upsilon are Lemma 1's, computed from the plant:
   Theta = i2 I/(I + i2) (kg m^2), Upsilon = i2 m0 g sin(theta1)/(I + i2) (N m);
2. k1(0) > 1 and km = 1;
3. omega1 <= 1 s^-3, gamma1 <= 1, eps <= 1e-3 s^-1 and eta <= 1e-3 s^-3, all > 0;
4. the controller moves the pendulum from its initial condition to the upright and holds
   it there: before any push, |theta1| falls to half of |theta1(0)| and never exceeds
   twice |theta1(0)| (a pendulum that is lifted and then falls over has not "moved from
   the initial condition" in a usable way);
5.-7. raising the parameter no longer pays. With the cost J = ISE/ISE_f + IAE/IAE_f +
   T_c/T_c,f (T_c: convergence time, settling plus recovery after the push, in the
   ``SETTLE_BAND`` of 0.02 rad; f: the step's first try), a raise "pays" if it lowers J
   by at least ``MIN_IMPROVEMENT`` below the kept try's (the first admissible try, then
   each raise that paid). Met once an admissible try is kept and a raise is not
   admissible (diverged, not balanced at the end, over step 8's chattering or saturation
   limit); or once a raise has paid and the next one does not; or after ``PATIENCE``
   raises in a row that do not pay before any has (the parameter does not matter);
8. the behaviour is satisfactory by every :class:`Satisfactory` criterion.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_core import metrics as metrics_mod
from sim_core.config.presets import load_preset
from sim_core.config.readings import BASELINE_READING, resolve_reading
from sim_core.config.scenario import Scenario
from sim_core.config.schema import ConfigError
from sim_core.config.values import REGISTRY, resolve, to_json, to_json_value, validate
from sim_core.controllers.astw import SPECS as ASTW_SPECS
from sim_core.engine import layout as Lo
from sim_core.model.plant import derive_plant

A = "controller.astw."
K_THETA = A + "Theta"
K_UPSILON = A + "Upsilon"
K_K1_0 = A + "k1_0"
K_KM = A + "km"
K_OMEGA1 = A + "omega1"
K_GAMMA1 = A + "gamma1"
K_EPS = A + "eps"
K_ETA = A + "eta"

STEP2_KM = 1.0  # km of step 2 (paper: km = 1)
STEP2_K1_0 = 2.0  # k1(0) of step 2 (paper: k1(0) > 1), 1/s^2 per sqrt(rad)
SMALL = {K_OMEGA1: 1.0, K_GAMMA1: 1.0, K_EPS: 1e-3, K_ETA: 1e-3}  # step 3's "small": at most these
MIN_IMPROVEMENT = 0.05  # steps 5-7: a raise must lower J by at least this fraction to pay
TAIL = 3.0  # s: the "end of the run" window for the balance check
BALANCED = 0.05  # rad: |theta1| must stay below this over the last TAIL seconds
# rad: the band of the tuner's settling, recovery and convergence times. Twice the lab's
# 0.01 rad settling band: on the testbed model that band lies at the noise floor (the
# inclinometer's 0.05 deg noise), where the last exit from it varies from 3 s to 19 s
# between noise seeds of the same gains.
SETTLE_BAND = 2 * metrics_mod.SETTLING_BAND
PATIENCE = 8  # steps 5-7: this many raises in a row that do not pay, before any has paid, stop a sweep

Metrics = Mapping[str, Any]


# ---------------------------------------------------------------- the metrics of a try
def _settle(log: np.ndarray, dt: float, t0: float, t_push: float, t_end: float, band: float) -> tuple[Any, Any]:
    """(settling time from t0 before t_push, recovery time after t_push) in ``band``, s;
    None where |theta1| never stays in the band; recovery None without a push."""
    before = metrics_mod.compute(log, dt, (t0, t_push), settling_band=band).get("settling_time")
    settling = None if before is None else float(before) - t0
    recovery = None
    if t_push < t_end:
        after = metrics_mod.compute(log, dt, (t_push, t_end), settling_band=band).get("settling_time")
        recovery = None if after is None else float(after) - t_push
    return settling, recovery


def run_metrics(log: np.ndarray, dt: float, config: Mapping[str, Any], diverged: bool = False) -> dict[str, Any]:
    """What the criteria read from a run's log (rows x ``layout.COLUMNS``), JSON-safe.

    Besides :func:`sim_core.metrics.compute`'s ISE (rad^2 s), IAE (rad s), chattering
    (N m/s), peak |tau| (N m): ``settling_time`` (s from the log's start until |theta1|
    stays within ``SETTLE_BAND``, before any push; None: never), ``recovery_time`` (s
    from the push until back in that band for good; None: never, or no push in the log),
    ``convergence_time`` (s: the two added, a part that never settles counting as its
    whole length), ``saturated_fraction``
    (share of control steps saturated), ``peak_voltage`` (V, None without the motor),
    ``tail_max_abs_theta1`` (rad, last ``TAIL`` s), ``balanced`` (not diverged and that
    tail below ``BALANCED``), ``moved`` (step 4's test: before any push, |theta1| reaches
    half of |theta1(0)| and never exceeds twice |theta1(0)|), ``moved_at`` (s) and
    ``theta1_0`` (rad, the log's first angle).
    """
    if log.shape[0] == 0:
        return {"samples": 0, "diverged": bool(diverged), "balanced": False, "moved": False}
    t = log[:, Lo.L_T]
    t0, t_end = float(t[0]), float(t[-1] + dt)
    out = metrics_mod.json_safe(metrics_mod.compute(log, dt))
    push_t = float(config["push.t"])
    has_push = math.isfinite(push_t) and t0 < push_t < t_end
    t_push = push_t if has_push else t_end
    out["push_in_log"] = has_push
    settling, recovery = _settle(log, dt, t0, t_push, t_end, SETTLE_BAND)
    out["settle_band"] = SETTLE_BAND
    out["settling_time"], out["recovery_time"] = settling, recovery
    out["convergence_time"] = (t_push - t0 if settling is None else settling) + (
        (t_end - t_push if recovery is None else recovery) if has_push else 0.0
    )
    out["saturated_fraction"] = float(np.mean(log[:, Lo.L_SAT] != 0.0))
    volts = log[:, Lo.L_VOLT]
    out["peak_voltage"] = float(np.max(np.abs(volts))) if bool(config["actuator.motor"]) else None
    th = np.abs(log[:, Lo.L_TH1])
    out["tail_max_abs_theta1"] = float(np.max(th[t >= t_end - TAIL - 1e-12]))
    out["diverged"] = bool(diverged)
    out["balanced"] = bool(not diverged and t_end - t0 >= TAIL and out["tail_max_abs_theta1"] < BALANCED)
    theta0 = float(th[0])
    out["theta1_0"] = float(log[0, Lo.L_TH1])
    before_push = th[t < t_push - 1e-12]
    half = np.nonzero(before_push <= 0.5 * theta0)[0]
    moved_at = None
    fell = diverged and not has_push  # diverged before any push
    if theta0 > 1e-6 and half.size and not fell and float(np.max(before_push)) <= 2.0 * theta0:
        moved_at = float(t[int(half[0])]) - t0
    out["moved"] = moved_at is not None
    out["moved_at"] = moved_at
    out["min_abs_theta1_before_push"] = float(np.min(before_push)) if before_push.size else None
    out["max_abs_theta1_before_push"] = float(np.max(before_push)) if before_push.size else None
    return out


def aggregate(runs: Sequence[Metrics]) -> dict[str, Any]:
    """Medians over several seeds' :func:`run_metrics` (a never-settled run counts as
    infinitely late); ``diverged`` if any diverged, ``balanced``/``moved`` if all are."""
    if len(runs) == 1:
        return {**runs[0], "seeds": 1}
    out: dict[str, Any] = {}
    for key in runs[0]:
        vals = [r.get(key) for r in runs]
        if key == "diverged" or key == "push_in_log":
            out[key] = any(bool(v) for v in vals)
        elif key in ("balanced", "moved"):
            out[key] = all(bool(v) for v in vals)
        elif key in ("settling_time", "recovery_time", "moved_at"):
            med = float(np.median([math.inf if v is None else float(v) for v in vals]))
            out[key] = med if math.isfinite(med) else None
        elif all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            out[key] = float(np.median(np.asarray(vals, dtype=float)))
        else:
            out[key] = vals[0]
    out["seeds"] = len(runs)
    return out


# ---------------------------------------------------------------- readouts and tries
@dataclass(frozen=True)
class Readout:
    """A criterion's verdict: ``met``, the numbers it is based on, and why."""

    step: int
    met: bool
    values: dict[str, Any]
    explanation: str

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"step": self.step, "met": self.met, "values": jsonable(self.values), "explanation": self.explanation}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Readout:
        """Inverse of :meth:`to_json`."""
        return cls(int(d["step"]), bool(d["met"]), dict(d["values"]), str(d["explanation"]))


@dataclass
class TryRecord:
    """One try at a step: the values of the step's keys, the run's metrics, the verdict."""

    step: int
    values: dict[str, Any]
    metrics: dict[str, Any] | None = None
    readout: Readout | None = None
    label: str = ""

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "step": self.step,
            "label": self.label,
            "values": jsonable(self.values),
            "metrics": None if self.metrics is None else jsonable(self.metrics),
            "readout": None if self.readout is None else self.readout.to_json(),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> TryRecord:
        """Inverse of :meth:`to_json`."""
        ro = d.get("readout")
        return cls(
            step=int(d["step"]),
            values=dict(d["values"]),
            metrics=None if d.get("metrics") is None else dict(d["metrics"]),
            readout=None if ro is None else Readout.from_json(ro),
            label=str(d.get("label", "")),
        )


def jsonable(x: Any) -> Any:
    """``x`` with mappings and sequences made JSON-ready (infinities as "inf", NaN as None)."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, float):
        return to_json_value(x) if not math.isnan(x) else None
    return x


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

    def check(self, m: Metrics) -> dict[str, dict[str, Any]]:
        """Each criterion: ``{value, limit, ok}``."""
        lim = self.limits(float(m.get("theta1_0", 0.0)))
        out: dict[str, dict[str, Any]] = {
            "diverged": {"value": bool(m.get("diverged")), "limit": False, "ok": not m.get("diverged")},
            "balanced": {
                "value": m.get("tail_max_abs_theta1"),
                "limit": BALANCED,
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
    return Readout(4, False, values, f"With Theta = {theta_used:.6g} {why}: increase Theta.")


def _fmt_num(v: Any) -> str:
    return "-" if v is None else f"{float(v):.4g}"


def admissible(m: Metrics, sat: Satisfactory = SATISFACTORY) -> tuple[bool, str]:
    """Steps 5-7: a try counts only if balanced at the end (not diverged), within the
    chattering and saturation limits of step 8."""
    if m.get("diverged"):
        return False, "diverged"
    if not m.get("balanced"):
        return False, f"not balanced over the last {TAIL:g} s (max |theta1| {m.get('tail_max_abs_theta1')})"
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


def sweep_criterion(step: int, keys: tuple[str, ...]) -> Criterion:
    """The criterion of steps 5-7 (see the module docstring): met when raising no longer pays."""

    def criterion(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
        names = ", ".join(k.removeprefix(A) for k in keys)
        if m is None:
            return Readout(step, False, {}, "Needs a run.")
        earlier = _step_tries(history, step)
        first = earlier[0].metrics if earlier and earlier[0].metrics is not None else m
        ok, why = admissible(m)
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
        if not earlier:
            return Readout(step, False, values, f"First try of step {step}: raise {names} to see the trend.")
        if kept is None:
            if not ok:
                return Readout(step, False, values, f"Not admissible yet ({why}): raise {names} further.")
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


def criterion_step8(config: Mapping[str, Any], m: Metrics | None, history: History) -> Readout:
    """Met when every :class:`Satisfactory` criterion holds."""
    if m is None:
        return Readout(8, False, {}, "Needs a run.")
    checks = SATISFACTORY.check(m)
    failed = [k for k, c in checks.items() if not c["ok"]]
    trend = []
    for h in [*_step_tries(history, 8), None]:
        hm = m if h is None else h.metrics
        assert hm is not None
        row = {"km": config[K_KM] if h is None else h.values.get(K_KM)}
        row.update({k: hm.get(k) for k in ("settling_time", "recovery_time", "ise", "iae", "chattering")})
        row["saturated_fraction"] = hm.get("saturated_fraction")
        row["met"] = all(c["ok"] for c in SATISFACTORY.check(hm).values())
        trend.append(row)
    values = {"km": config[K_KM], "checks": checks, "trend": trend}
    if not failed:
        return Readout(8, True, values, f"Satisfactory with km = {config[K_KM]:.6g}: every criterion holds.")
    parts = []
    for k in failed:
        c = checks[k]
        parts.append("diverged" if k == "diverged" else f"{k} = {_fmt_num(c['value'])} (limit {_fmt_num(c['limit'])})")
    return Readout(8, False, values, "Not satisfactory: " + "; ".join(parts) + ". Increase km.")


# ---------------------------------------------------------------- the steps
@dataclass(frozen=True)
class TuningStep:
    """One step of the algorithm: the paper's instruction and what it unlocks.

    ``unlocks``: the keys a user (or the tuner) may change at this step; ``derived``: keys
    that follow them by a stated rule (step 8 keeps (20)'s k1(0) > km: k1(0) = km + the
    margin k1(0) - km of step 2); ``needs_run``: whether the criterion reads a run.
    """

    number: int
    instruction: str
    instruction_tex: str
    unlocks: tuple[str, ...]
    criterion: Criterion
    met_means: str
    needs_run: bool
    derived: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form for a wizard panel."""
        return {
            "number": self.number,
            "instruction": self.instruction,
            "instruction_tex": self.instruction_tex,
            "unlocks": list(self.unlocks),
            "derived": list(self.derived),
            "met_means": self.met_means,
            "needs_run": self.needs_run,
        }


def _schema_keys(step: int, extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    keys = [s.key for s in ASTW_SPECS if step in s.tuning_steps or s.key in extra]
    return tuple(keys)


_TEXT = (
    (
        "Compute the expressions of Θ and Υ, taking into account the invertible change of control.",
        r"Compute the expressions of  $\Theta$  and  $\Upsilon$ , taking into account the invertible change of "
        r"control.",
    ),
    (
        "Set the values of k₁ and kₘ such that k₁(0) > 1 and kₘ = 1.",
        r"Set the values of  $k_1$  and  $k_m$  such that  $k_1(0) > 1$  and  $k_m = 1$ .",
    ),
    (
        "Initialization of ω₁, γ₁, ε and η with small values.",
        r"Initialization of  $\omega_1$ ,  $\gamma_1$ ,  $\varepsilon$  and  $\eta$  with small values.",
    ),
    (
        "Increase the value of Θ(q) until the pendulum is able to move from the initial condition.",
        r"Increase the value of  $\Theta(q)$  until the pendulum is able to move from the initial condition.",
    ),
    (
        "For fixed values of γ₁, ε and η, increase ω₁.",
        r"For fixed values of  $\gamma_1$ ,  $\varepsilon$  and  $\eta$ , increase  $\omega_1$ .",
    ),
    (
        "For fixed values of ω₁, ε and η, increase γ₁.",
        r"For fixed values of  $\omega_1$ ,  $\varepsilon$  and  $\eta$ , increase  $\gamma_1$ .",
    ),
    (
        "Set the values of ω₁ and γ₁ and increase the value of ε and η.",
        r"Set the values of  $\omega_1$  and  $\gamma_1$  and increase the value of  $\varepsilon$  and  $\eta$ .",
    ),
    (
        "Increase the value of kₘ until obtaining a satisfactory behavior.",
        r"Increase the value of  $k_m$  until obtaining a satisfactory behavior.",  # the extracted text garbles k_m
    ),
)

_MET = (
    "The controller's Theta and Upsilon equal Lemma 1's Theta = i2 I/(I + i2) and "
    "Upsilon = i2 m0 g sin(theta1)/(I + i2), computed from the plant.",
    "k1(0) > 1 and km = 1.",
    "0 < omega1 <= 1 s^-3, 0 < gamma1 <= 1, 0 < eps <= 1e-3 s^-1, 0 < eta <= 1e-3 s^-3.",
    "The pendulum moves from its initial condition to the upright and stays there: before any push, |theta1| "
    "reaches half of |theta1(0)| and never exceeds twice |theta1(0)|.",
    *(
        [
            f"Raising {names} no longer pays. A raise pays if it lowers J = ISE/ISE_f + IAE/IAE_f + T_c/T_c,f "
            "(T_c: settling plus recovery time in a 0.02 rad band; f: the step's first try) by "
            f"{100 * MIN_IMPROVEMENT:g} % below the kept try's (the first admissible try, then each raise that "
            "paid). Met when a raise is not admissible (diverged, "
            f"|theta1| >= {BALANCED:g} rad over the last {TAIL:g} s, over step 8's chattering or saturation limit) "
            f"after an admissible try, when a raise does not pay after one has paid, or after {PATIENCE} raises in "
            "a row that do not pay before any has. The kept try's values are kept."
            for names in ("omega1", "gamma1", "eps and eta")
        ]
    ),
    "Satisfactory: not diverged, |theta1| < 0.05 rad over the last 3 s, settling time <= 5 s and recovery after "
    "the push <= 3 s (in a 0.02 rad band), ISE <= theta1(0)^2 t_ref/2 and IAE <= |theta1(0)| t_ref (t_ref = 2 s), "
    "chattering <= 50 N m/s, saturated <= 1 % of the time.",
)

_CRITERIA: tuple[Criterion, ...] = (
    criterion_step1,
    criterion_step2,
    criterion_step3,
    criterion_step4,
    sweep_criterion(5, _schema_keys(5)),
    sweep_criterion(6, _schema_keys(6)),
    sweep_criterion(7, _schema_keys(7)),
    criterion_step8,
)

STEPS: tuple[TuningStep, ...] = tuple(
    TuningStep(
        number=n,
        instruction=_TEXT[n - 1][0],
        instruction_tex=_TEXT[n - 1][1],
        unlocks=_schema_keys(n, {1: (K_THETA, K_UPSILON), 4: (K_THETA,)}.get(n, ())),
        criterion=_CRITERIA[n - 1],
        met_means=_MET[n - 1],
        needs_run=n >= 4,
        derived=(K_K1_0,) if n == 8 else (),
    )
    for n in range(1, 9)
)
TUNED_KEYS: tuple[str, ...] = tuple(dict.fromkeys(k for s in STEPS for k in (*s.unlocks, *s.derived)))


def step(number: int) -> TuningStep:
    """The step ``number`` (1-8)."""
    if not 1 <= number <= len(STEPS):
        raise ValueError(f"step must be 1-{len(STEPS)}, got {number}")
    return STEPS[number - 1]


def steps_json() -> list[dict[str, Any]]:
    """Every step's description, for a wizard panel."""
    return [s.to_json() for s in STEPS]


def judge(number: int, config: Mapping[str, Any], m: Metrics | None, history: History = ()) -> Readout:
    """Step ``number``'s readout for a run of ``config`` with metrics ``m`` (None for steps
    1-3, which read the configuration only) after the tries ``history``."""
    return step(number).criterion(config, m, history)


def prescribed_values(number: int, config: Mapping[str, Any]) -> dict[str, Any]:
    """The values steps 1-3 prescribe (step 1: Lemma 1's; 2: k1(0) = 2, km = 1; 3: the
    :data:`SMALL` values); empty for the steps that are searched."""
    if number == 1:
        v = lemma1_values(config)
        return {K_THETA: v["Theta"], K_UPSILON: v["Upsilon"]}
    if number == 2:
        return {K_K1_0: STEP2_K1_0, K_KM: STEP2_KM}
    if number == 3:
        return dict(SMALL)
    return {}


def k1_0_for_km(km: float, chosen_step2: Mapping[str, Any]) -> float:
    """Step 8's derived k1(0): km plus step 2's margin k1(0) - km, so k1(0) > km holds."""
    margin = float(chosen_step2.get(K_K1_0, STEP2_K1_0)) - float(chosen_step2.get(K_KM, STEP2_KM))
    return km + max(margin, 0.0)


# ---------------------------------------------------------------- the wizard's state
WIZARD_VERSION = 1


@dataclass
class WizardState:
    """A walk through the 8 steps: the scenario, the current step, the values kept at each
    step and every try. ``base`` are the scenario's overrides (a preset's), ``sources``
    their sources; the configuration to run is ``base`` overlaid by the kept values in step
    order (:meth:`config`)."""

    base: dict[str, Any]
    sources: dict[str, str] = field(default_factory=dict)
    preset: str | None = None
    current: int = 1
    chosen: dict[int, dict[str, Any]] = field(default_factory=dict)
    history: list[TryRecord] = field(default_factory=list)

    @classmethod
    def for_preset(cls, name: str, reading: str | None = BASELINE_READING) -> WizardState:
        """A fresh walk on preset ``name`` under ``reading`` (default: the presets as they are;
        None: the default reading) with the ASTW in force: the scenario of
        :mod:`sim_core.config.scenario`'s rule, each value with its source."""
        p = load_preset(name)
        r = resolve_reading(reading)
        base = Scenario(name, "astw", r.name).overrides()
        sources = dict(p.sources)
        if p.overrides.get("controller.name", "astw") != "astw":
            sources.update(p.controller_gains("astw")[1])
            sources["controller.name"] = "the 8-step algorithm tunes the ASTW"
        sources.update({k: f"reading {r.name}: {v}" for k, v in r.sources_for(name).items()})
        return cls(base=base, sources=sources, preset=name)

    # -------------------------------------------------------------- navigation
    @property
    def step(self) -> TuningStep:
        """The current :class:`TuningStep`."""
        return step(self.current)

    def next(self) -> int:
        """Go to the next step (stays at 8); returns the current step number."""
        self.current = min(self.current + 1, len(STEPS))
        return self.current

    def back(self) -> int:
        """Go to the previous step (stays at 1); the values kept later stay recorded."""
        self.current = max(self.current - 1, 1)
        return self.current

    def locked(self) -> tuple[str, ...]:
        """The tunable keys the current step does not unlock."""
        return tuple(k for k in TUNED_KEYS if k not in self.step.unlocks)

    # -------------------------------------------------------------- values
    def config(self, upto: int | None = None) -> dict[str, Any]:
        """Resolved configuration: ``base`` and the values kept at steps 1..``upto`` (all)."""
        last = len(STEPS) if upto is None else upto
        layers = [self.chosen[n] for n in sorted(self.chosen) if n <= last]
        return resolve(self.base, *layers)

    def choose(self, values: Mapping[str, Any], number: int | None = None) -> dict[str, Any]:
        """Keep ``values`` at step ``number`` (default: the current one) and return them
        validated. Only the step's unlocked and derived keys are accepted (else
        :class:`ConfigError`); at step 8 a km without k1(0) also sets k1(0) by
        :func:`k1_0_for_km`."""
        n = self.current if number is None else number
        st = step(n)
        clean: dict[str, Any] = {}
        for key, value in values.items():
            if key not in st.unlocks and key not in st.derived:
                raise ConfigError(key, f"locked at step {n} (it unlocks {', '.join(st.unlocks)})")
            clean[key] = validate(key, value)
        if n == 8 and K_KM in clean and K_K1_0 not in clean:
            clean[K_K1_0] = k1_0_for_km(clean[K_KM], self.chosen.get(2, {}))
        self.chosen[n] = {**self.chosen.get(n, {}), **clean}
        return clean

    def evaluate(
        self,
        config: Mapping[str, Any],
        log: np.ndarray | None = None,
        dt: float | None = None,
        diverged: bool = False,
        label: str = "",
    ) -> TryRecord:
        """Judge a try at the current step (a finished run's ``log``; none for steps 1-3),
        record it in the history and return it."""
        m = None
        if log is not None:
            m = run_metrics(log, float(config["sim.dt"]) if dt is None else dt, config, diverged)
        return self.record(config, m, label)

    def record(self, config: Mapping[str, Any], m: Metrics | None, label: str = "") -> TryRecord:
        """Judge a try at the current step from its metrics ``m`` (:func:`run_metrics`, or
        :func:`aggregate` over seeds), record it in the history and return it."""
        st = self.step
        values = {k: config[k] for k in (*st.unlocks, *st.derived)}
        readout = st.criterion(config, m, self.history)
        rec = TryRecord(st.number, values, None if m is None else dict(m), readout, label)
        self.history.append(rec)
        return rec

    # -------------------------------------------------------------- persistence
    def to_json(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_json` reads it back."""
        return {
            "version": WIZARD_VERSION,
            "preset": self.preset,
            "current": self.current,
            "base": to_json(self.base),
            "sources": dict(self.sources),
            "chosen": {str(n): to_json(v) for n, v in sorted(self.chosen.items())},
            "history": [h.to_json() for h in self.history],
        }

    def dumps(self) -> str:
        """:meth:`to_json` as a JSON string (keys sorted)."""
        return json.dumps(self.to_json(), sort_keys=True)

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> WizardState:
        """Inverse of :meth:`to_json` (every value validated again)."""
        if d.get("version") != WIZARD_VERSION:
            raise ConfigError("version", f"unsupported wizard state version {d.get('version')!r}")
        base = {k: validate(k, v) for k, v in dict(d["base"]).items()}
        resolve(base)
        chosen = {int(n): {k: validate(k, v) for k, v in vals.items()} for n, vals in d.get("chosen", {}).items()}
        current = int(d.get("current", 1))
        step(current)
        return cls(
            base=base,
            sources=dict(d.get("sources", {})),
            preset=d.get("preset"),
            current=current,
            chosen=chosen,
            history=[TryRecord.from_json(h) for h in d.get("history", [])],
        )

    def kept_sources(self) -> dict[str, str]:
        """A source for every kept key: the last step that set it."""
        out: dict[str, str] = {}
        for n in sorted(self.chosen):
            for key in self.chosen[n]:
                out[key] = f"tuned by the 8-step wizard, step {n}"
        return out

    def preset_toml(self, title: str, description: str = "") -> str:
        """The scenario with the kept values as a preset (see :func:`preset_toml`)."""
        kept = {k: v for n in sorted(self.chosen) for k, v in self.chosen[n].items()}
        return preset_toml(title, description, self.base, self.sources, kept, self.kept_sources())


# ---------------------------------------------------------------- preset export
def _toml_value(key: str, v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            raise ConfigError(key, "NaN cannot be exported")
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    raise ConfigError(key, f"cannot export {v!r} to TOML")


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)  # a JSON string is a valid TOML basic string


def preset_toml(
    title: str,
    description: str,
    base: Mapping[str, Any],
    base_sources: Mapping[str, str],
    kept: Mapping[str, Any],
    kept_sources: Mapping[str, str],
) -> str:
    """A self-contained preset: ``base``'s keys with their sources, then the ``kept`` keys
    (overriding the base's) with theirs. Keys with a None value (derived) are left out.
    Raises :class:`ConfigError` if a key has no source."""
    merged: dict[str, Any] = {k: v for k, v in base.items() if v is not None}
    sources = {k: base_sources.get(k, "") for k in merged}
    for key, value in kept.items():
        if value is None:
            merged.pop(key, None)
            sources.pop(key, None)
            continue
        merged[key] = value
        sources[key] = kept_sources.get(key, "")
    for key in merged:
        REGISTRY.spec(key)
        if not str(sources.get(key, "")).strip():
            raise ConfigError(key, "has no source")
    lines = [f"title = {_toml_str(title)}", f"description = {_toml_str(description)}", "", "[set]"]
    lines += [f"{_toml_str(k)} = {_toml_value(k, v)}" for k, v in merged.items()]
    lines += ["", "[source]"]
    lines += [f"{_toml_str(k)} = {_toml_str(sources[k])}" for k in merged]
    return "\n".join(lines) + "\n"
