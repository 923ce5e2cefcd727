"""The verdict of an analysis: the linearisation, the gain-dependent check and the verification run together, with reasons.

"unstable": the linearisation about the upright is unstable (continuous or sampled), or the
verification run diverged or ended fallen. "not verified": the gain-dependent check fails
(reaching at x0, the sampled band, the ASTW's k1 above its sampled runaway gain at the
run's end) or the run did not settle unsaturated; also when no run was made. "verified":
none of these. Each reason names what it assumes.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from sim_core.analysis.gains import Band, Reaching
from sim_core.analysis.verify import Verification

if TYPE_CHECKING:
    from sim_core.analysis.report import Analysis

REACHING_ASSUMES = "reaching at the initial condition, state frozen (sigma_dot = Psi + b u)"


def band_assumes(dt: float) -> str:
    """The chattering band's label."""
    return f"sampled at dt = {dt:.3g} s, near sigma = 0 (period-2 orbit of the k1 term)"


def verification_assumes(duration: float) -> str:
    """The verification run's label."""
    return f"a {duration:.3g} s run of the lab's simulation from the initial condition"


def verdict_of(a: Analysis) -> tuple[str, tuple[str, ...]]:
    """("verified" | "not verified" | "unstable", reasons) of the analysis ``a`` (see the module)."""
    unstable: list[str] = []
    unverified: list[str] = []
    lin = "linearised at the upright"
    if not a.stable:
        unstable.append(f"{lin}: the closed loop is unstable")
    elif a.discrete_poles and not a.discrete_stable:
        unstable.append(f"{lin}, sampled at dt = {a.dt:.3g} s: a pole outside the unit circle")
    if a.reaching is not None and not a.reaching.ok:
        unverified.append(f"{REACHING_ASSUMES}: {a.reaching.reason}")
    if a.band is not None and not a.band.ok:
        unverified.append(f"{band_assumes(a.band.dt)}: {a.band.reason}")
    v = a.verification
    if v is None:
        unverified.append("no verification run")
    else:
        k1_star = None if a.band is None else a.band.k1_runaway
        if k1_star is not None and a.band is not None and a.band.ok and (v.final_k1 or 0.0) > k1_star:
            unverified.append(
                f"{band_assumes(v.dt)}: k1 = {v.final_k1:.4g} at the end of the {v.duration:.3g} s run"
                f" is above k1* = {k1_star:.4g}: the sampled band exceeds mu, k1 climbs for ever"
            )
        if not v.ok:
            (unstable if v.unstable else unverified).append(f"{verification_assumes(v.duration)}: {v.reason}")
    if unstable:
        return "unstable", tuple(unstable + unverified)
    if unverified:
        return "not verified", tuple(unverified)
    return "verified", ("linearisation stable, gain check passed, verification run settled unsaturated",)


def _clean(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(x, float) and not math.isfinite(x) else x) for k, x in d.items()}


def reaching_json(r: Reaching | None) -> dict[str, Any] | None:
    """The reaching check as JSON (non-finite numbers as null), with its label."""
    return None if r is None else {**_clean(asdict(r)), "assumes": REACHING_ASSUMES}


def band_json(b: Band | None) -> dict[str, Any] | None:
    """The sampled chattering band as JSON (non-finite numbers as null), with its label."""
    return None if b is None else {**_clean(asdict(b)), "assumes": band_assumes(b.dt)}


def verification_json(v: Verification | None) -> dict[str, Any] | None:
    """The verification run as JSON (non-finite numbers as null), with its label."""
    return None if v is None else {**_clean(asdict(v)), "assumes": verification_assumes(v.duration)}
