"""Synthetic finished runs for the claim tests: log columns given as functions of t."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from iwip_lab.studies import claim_criteria as criteria
from iwip_lab.studies.sweep import RunOutcome
from sim_core import metrics as metrics_mod
from sim_core.engine import layout as Lo

Signal = Callable[[np.ndarray], np.ndarray] | float


def outcome(
    controller: str = "astw",
    config: dict[str, Any] | None = None,
    *,
    t_end: float = 10.0,
    dt: float = 0.01,
    status: str = "ok",
    label: str = "run",
    **signals: Signal,
) -> RunOutcome:
    """A finished run of ``t_end`` s at ``dt`` s whose log columns (by layout name) are the given
    functions of t or constants (others zero); stable as the report states it (|theta1| < 0.05 rad
    over the last 2 s, not diverged)."""
    n = round(t_end / dt)
    t = np.arange(n) * dt
    log = np.zeros((n, Lo.N_L))
    log[:, Lo.L_T] = t
    for name, sig in signals.items():
        log[:, Lo.L[name]] = sig(t) if callable(sig) else sig
    tail = float(np.max(np.abs(log[-round(2.0 / dt) :, Lo.L_TH1])))
    return RunOutcome(
        index=0,
        label=label,
        group="",
        preset=None,
        controller=controller,
        values={},
        status=status,
        message="",
        t_end=n * dt,
        dt=dt,
        metrics=metrics_mod.compute(log, dt),
        tail_max_abs_theta1=tail,
        stable=status == "ok" and tail < 0.05,
        config=config or {},
        wall=0.0,
        log=log,
    )


def results(**groups: Any) -> criteria.Results:
    """The reproduction's runs by scenario: ``groups`` over empty ones."""
    base: dict[str, Any] = {"s1_case1": [], "s1_case2": [], "s2": [], "s3": {}, "exp1": {}, "exp2": {}}
    return criteria.Results(**{**base, **groups})
