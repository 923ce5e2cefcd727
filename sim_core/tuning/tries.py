"""A try of the 8-step tuning: the keys it tunes, its thresholds, the metrics read from a run's
log (:func:`run_metrics`, :func:`aggregate` over seeds), a criterion's :class:`Readout` and
the :class:`TryRecord` kept for it."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from sim_core import metrics as metrics_mod
from sim_core.config.values import to_json_value
from sim_core.engine import layout as Lo
from sim_core.systems import system_class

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
# in q1's unit: the TORA's and the Acrobot's settling band, the "converged" |q1| of their Remark 1 claims
# (docs/systems.md: |q1| < 1e-3 in q1's unit); the balance limit keeps the IWIP's ratio BALANCED/SETTLE_BAND
CLASS_ONE_BAND = 1e-3
CLASS_ONE_BALANCED = CLASS_ONE_BAND * BALANCED / SETTLE_BAND

Metrics = Mapping[str, Any]


@dataclass(frozen=True)
class Frame:
    """The tracked coordinate q1 the criteria read (the log's first column): its name in the
    readouts, its unit, the settling band and the balance limit (in that unit)."""

    system: str
    q1: str
    unit: str
    settle_band: float
    balanced: float


IWIP_FRAME = Frame("iwip", "theta1", "rad", SETTLE_BAND, BALANCED)


def frame_of(config: Mapping[str, Any]) -> Frame:
    """The :class:`Frame` of a configuration's ``system.name`` (the IWIP's without one)."""
    return frame_for(str(config.get("system.name", "iwip")))


def frame_for(system: str) -> Frame:
    """The :class:`Frame` of ``system``: q1's name and unit from its module's first coordinate."""
    if system == "iwip":
        return IWIP_FRAME
    q1 = system_class(system).coordinates[0]
    return Frame(system, q1.name, q1.unit, CLASS_ONE_BAND, CLASS_ONE_BALANCED)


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
    """What the criteria read from a run's log (rows x ``layout.COLUMNS``), JSON-safe; the
    angles below are q1 in its unit and the bands the system's (:func:`frame_of`).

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
    frame = frame_of(config)
    out = metrics_mod.json_safe(metrics_mod.compute(log, dt))
    push_t = float(config["push.t"])
    has_push = math.isfinite(push_t) and t0 < push_t < t_end
    t_push = push_t if has_push else t_end
    out["push_in_log"] = has_push
    settling, recovery = _settle(log, dt, t0, t_push, t_end, frame.settle_band)
    out["settle_band"] = frame.settle_band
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
    out["balanced"] = bool(not diverged and t_end - t0 >= TAIL and out["tail_max_abs_theta1"] < frame.balanced)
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


class Trials(Protocol):
    """What runs a walk's tries: ``metrics`` of one try of a configuration (:func:`run_metrics`'s,
    or :func:`aggregate`'s over seeds), ``count`` tries so far."""

    count: int

    def metrics(self, config: Mapping[str, Any]) -> dict[str, Any]:
        """The metrics of one try of ``config`` (a resolved configuration)."""
        ...
