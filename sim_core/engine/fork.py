"""Forking a run at a past control step: the exact state there, continued with today's settings.

A run is a pure function of its replay document (the configuration at the last reset plus
every change with its step, :meth:`Simulation.replay_document`), so the state at step ``K``
(plant state, controller and sensor states, the noise generator, a push in progress, the
one-off push restore and the pending non-live keys) is recovered exactly by re-simulating
the document truncated to its first ``K`` steps (:func:`truncate_document`), from t = 0 or,
given a state the run stored at a step ``S <= K`` (``sim_core/engine/snapshot.py``: the run
library keeps one per checkpoint), from that state: ``K - S`` steps. :func:`fork`
then applies the settings in force now as one ``set`` event at step ``K``, so the fork's own
replay document repeats it byte for byte (``iwip-lab simulate --replay``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from sim_core.config.schema import ConfigError
from sim_core.config.values import REGISTRY, resolve
from sim_core.engine.simulation import Simulation, replay, replay_events, replay_steps, resume
from sim_core.engine.snapshot import SimState, StateFormatError, fits

SCHEDULE_KEYS = frozenset({"push.t"})
"""Keys that say *when* something happens: they belong to the past being forked, not to the settings."""


def settings_now(sim: Simulation) -> dict[str, Any]:
    """The settings in force in ``sim``: its configuration without the one-off pushes in
    progress (the values a reset keeps) and with its pending non-live keys."""
    restore = getattr(sim, "_before_push", {})  # keys a button push changed, with their values before it
    return resolve(sim.config, restore, sim.pending)


def truncate_document(doc: Mapping[str, Any], step: int) -> dict[str, Any]:
    """The replay document of the first ``step`` control steps of ``doc``'s run (events at
    steps < ``step``: those at ``step`` itself would act on the row the fork recomputes)."""
    total = replay_steps(doc)
    if isinstance(step, bool) or not isinstance(step, int) or not 0 <= step <= total:
        raise ConfigError("step", f"expected a control step in [0, {total}], got {step!r}")
    raw = doc.get("events", [])
    if not isinstance(raw, list):
        raise ConfigError("events", "expected a list of events")
    events = [e for e in raw if isinstance(e, Mapping) and _event_step(e) < step]
    duration = doc.get("duration")
    out = dict(doc)
    out["events"] = [dict(e) for e in events]
    out["steps"] = step
    out["duration"] = float(duration) * step / total if total and isinstance(duration, int | float) else 0.0
    return out


def _event_step(event: Mapping[str, Any]) -> int:
    try:
        return int(event["step"])
    except (KeyError, TypeError, ValueError, OverflowError):
        return -1  # malformed: kept, so that replay() names it


def fork(
    doc: Mapping[str, Any],
    step: int,
    settings: Mapping[str, Any] | None = None,
    window_rows: int | None = None,
    state: SimState | None = None,
    past: np.ndarray | None = None,
) -> Simulation:
    """The run of ``doc`` re-simulated to control step ``step``, then continued with ``settings``.

    ``settings`` (e.g. :func:`settings_now` of the live run) are compared with the settings the
    run had at ``step``; the keys that differ (except :data:`SCHEDULE_KEYS`) are applied as one
    ``set`` event at ``step``, non-live keys going to ``pending`` as in any live change.
    ``window_rows``: keep only about that many newest rows in memory (the fork's
    :attr:`~Simulation.log_start` says where its log begins; the rows before are the run's).
    ``state``: one the run stored (see :func:`usable_state`); the fork re-simulates from it
    when it fits the truncated run (its log then starts at ``state.step``, or with ``past``, the
    run's rows just before it), else from t = 0.
    Raises :class:`ConfigError` naming the key or field on a bad document, step or value.
    """
    truncated = truncate_document(doc, step)
    if state is not None and usable_state(truncated, state):
        sim = resume(truncated, state, window_rows=window_rows, past=past)
    else:
        sim = replay(truncated, window_rows=window_rows)
    if settings:
        base = settings_now(sim)
        changes: dict[str, Any] = {}
        for key, value in settings.items():
            if key in SCHEDULE_KEYS or key not in REGISTRY:
                continue
            if key not in base or base[key] != value:
                changes[key] = value
        if changes:
            sim.set(changes)
    return sim


def usable_state(doc: Mapping[str, Any], state: SimState) -> bool:
    """Does ``state`` fit the run of replay document ``doc`` (:func:`sim_core.engine.snapshot.fits`)?"""
    return fits(state, [e.step for e in replay_events(doc)], replay_steps(doc))


def nearest_state(doc: Mapping[str, Any], step: int, records: Iterable[bytes]) -> SimState | None:
    """The first of ``records`` (state records, newest first) that can start a fork of
    ``doc``'s run at ``step`` (:func:`usable_state` of the truncated run); None: none can.
    Records that do not decode are passed over."""
    past = truncate_document(doc, step)
    for record in records:
        try:
            state = SimState.decode(record)
        except StateFormatError:
            continue
        if usable_state(past, state):
            return state
    return None
