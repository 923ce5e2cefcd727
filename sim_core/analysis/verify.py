"""A short headless verification run: the lab's own Simulation from the preset's initial condition, a few seconds, judged.

It sees what a linearisation cannot: the switching gains, the adaptation, the actuator's
saturation, the sampling, friction and (testbed) sensor noise, from x0 rather than from the
upright. It runs the configuration as given (gains, dt, ``init.*``, seed; the kernel's own law,
whatever ``controller.backend`` says: a C build is checked by its own tests) for
:data:`VERIFY_SECONDS` s (or ``sim.duration`` if shorter) with the push and the
disturbances of the configuration left on. After compilation a 5 s run takes about 1 ms at
dt = 6 ms and 3 ms at 1 ms (0.2 ms: 16 ms).

At most :data:`MAX_STEPS` steps (a finer dt shortens the run; its label says how long).

Judged, in this order: *diverged* (the kernel's bounds), *fallen* (|theta1| >= pi/2 rad at
the end), *not settled* (max |theta1| over the last :data:`FINAL_WINDOW` s above the lab's
settling band ``metrics.settling_band``, rad), *saturated at the end* (any saturated sample
in that window: the loop is not in the unsaturated regime the linearisation assumes).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core import metrics
from sim_core.config.schema import ConfigError
from sim_core.engine import layout as Lo
from sim_core.engine.backends import KERNEL
from sim_core.engine.simulation import Simulation

VERIFY_SECONDS = 5.0  # s of simulated time
FINAL_WINDOW = 1.0  # s at the run's end over which "settled" and "saturated at the end" are judged
FALLEN = math.pi / 2  # rad: |theta1| at the end at or beyond this is a fallen pendulum
MAX_STEPS = 100_000  # control steps at most (a fine dt shortens the run: about 0.1 s of CPU)


@dataclass(frozen=True)
class Verification:
    """The verification run's figures: times in s, angles in rad, k1 in the law's unit."""

    duration: float
    dt: float
    diverged: bool
    fallen: bool
    settled: bool
    band: float
    final_theta1: float
    max_abs_theta1: float
    final_window_max_abs_theta1: float
    saturated_fraction: float
    final_saturated_fraction: float
    peak_k1: float | None
    final_k1: float | None
    ok: bool
    unstable: bool
    reason: str


def _finite_or_none(values: np.ndarray, pick: str) -> float | None:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return None
    return float(np.max(v)) if pick == "max" else float(v[-1])


def verify(cfg: Mapping[str, Any], seconds: float = VERIFY_SECONDS) -> Verification | None:
    """Run ``cfg`` headless for min(``seconds``, ``sim.duration``) s and judge it (None if the kernel refuses it)."""
    duration = min(float(seconds), float(cfg["sim.duration"]), MAX_STEPS * float(cfg["sim.dt"]))
    try:
        sim = Simulation({**cfg, "controller.backend": KERNEL})
    except ConfigError:
        return None
    sim.run(duration)
    log = sim.log
    dt = sim.dt
    if log.shape[0] == 0:
        return None
    th = log[:, Lo.L_TH1]
    sat = log[:, Lo.L_SAT] != 0.0
    tail = max(1, min(log.shape[0], round(FINAL_WINDOW / dt)))
    band = float(metrics.options(sim.config)["settling_band"])
    final = float(th[-1])
    tail_max = float(np.max(np.abs(th[-tail:])))
    fallen = not math.isfinite(final) or abs(final) >= FALLEN
    settled = tail_max < band
    final_sat = float(np.mean(sat[-tail:]))
    t_end = float(log[-1, Lo.L_T] + dt)
    window = f"the last {tail * dt:.3g} s"
    problems = []
    if sim.diverged:
        problems.append(f"the run diverged at {t_end:.3g} s ({sim.diverged_reason})")
    elif fallen:
        problems.append(f"the pendulum fell: |theta1| = {abs(final):.3g} rad at {t_end:.3g} s")
    elif not settled:
        problems.append(f"not settled: max |theta1| = {tail_max:.3g} rad over {window} (band {band:.3g} rad)")
    if final_sat > 0:
        problems.append(
            f"saturated {100 * float(np.mean(sat)):.0f} % of the run, {100 * final_sat:.0f} % of {window}:"
            " outside the unsaturated regime the linearisation assumes"
        )
    reason = "; ".join(problems) or f"settled within {band:.3g} rad, unsaturated, over {window}"
    k1 = log[:, Lo.L_K1]
    return Verification(
        duration=t_end,
        dt=dt,
        diverged=sim.diverged,
        fallen=fallen,
        settled=settled,
        band=band,
        final_theta1=final,
        max_abs_theta1=float(np.max(np.abs(th))),
        final_window_max_abs_theta1=tail_max,
        saturated_fraction=float(np.mean(sat)),
        final_saturated_fraction=final_sat,
        peak_k1=_finite_or_none(k1, "max"),
        final_k1=_finite_or_none(k1, "last"),
        ok=not sim.diverged and not fallen and settled and final_sat == 0,
        unstable=sim.diverged or fallen,
        reason=reason,
    )
