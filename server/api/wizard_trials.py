"""The wizard's trials: each try of a step run by the wizard itself in the session, from the step's own start.

A trial (``POST .../wizard/trial``) resets the session to t = 0 with the configuration the
step starts from (the values kept at the steps before it, ``WizardState.trial_config``) and the
values tried on top (given, else the session's current ones of the step's keys), runs the
preset's whole scenario (``sim.duration``, its push included) at once in the session, so the
page's plots show it, and records it as a try labelled with the values it was run with. A
search (``POST .../wizard/search``, steps 4-8) runs the step's trials as the automatic tuner
does (``sim_core.tuning.autotune.Walk``): step 4 increases Theta by :data:`RATIO` from step 1's
until the pendulum moves from its initial condition, steps 5-7 raise their gains until raising
no longer pays, step 8 raises km until the behaviour is satisfactory (else keeps the try that
fails the fewest criteria); at most :data:`MAX_TRIES` trials per gain.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field, StrictBool

from server.api.deps import ManagerDep, SessionDep
from server.api.tool_models import Wizard
from server.api.validation import config_error, parse_params, validation_error
from server.api.wizard import live_config, serialised, show_trial, view, walk_of
from server.runs.recorder import whole_run
from server.sessions import budget
from server.sessions.errors import SessionError
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from sim_core import ConfigError, Simulation
from sim_core.tuning import steps as T
from sim_core.tuning.autotune import Budget, Walk

router = APIRouter(prefix="/api/sessions", tags=["wizard"])

RATIO = 2.0  # a search's raise: each trial's value is the previous one times this
MAX_TRIES = 12  # a search's trials per gain (the tuner's quick budget)
SEARCH = Budget("wizard", seeds=1, ratio=RATIO, max_tries=MAX_TRIES, compare_seeds=0)
MAX_TRIAL_STEPS = 1_000_000  # control steps a trial may run (as POST .../control's step)


class TrialRequest(BaseModel):
    """``POST .../wizard/trial``: one try of the current step, run from the step's start."""

    model_config = ConfigDict(extra="forbid")
    values: dict[str, Any] | None = Field(
        default=None, description="the step's keys to try (default: the session's current values of them)"
    )
    label: str = Field(default="", max_length=80, description="default: the values tried")
    keep: StrictBool = Field(default=False, description="also keep the values at this step")


class SessionTrials:
    """A walk's trials run in a live session (``sim_core.tuning.tries.Trials``): each a reset to
    t = 0 with the configuration, then the whole scenario stepped at once."""

    def __init__(self, session: Session, manager: SessionManager, step: int) -> None:
        self.session, self.manager, self.step = session, manager, step
        self.count = 0

    def metrics(self, config: Mapping[str, Any]) -> dict[str, Any]:
        """Run ``config`` in the session from t = 0 for its ``sim.duration`` and read the run's metrics."""
        session = self.session
        sim = Simulation(dict(config), preset=session.sim.preset, reading=session.sim.reading)
        steps = round(float(sim.config["sim.duration"]) / sim.dt)
        if not 0 < steps <= MAX_TRIAL_STEPS:
            raise SessionError(f"a trial runs sim.duration: {steps} control steps, expected 1-{MAX_TRIAL_STEPS}")
        others = [s for s in self.manager.sessions() if s is not session]
        budget.check_reservation(self.manager.settings, others, sim.dt, "the wizard's trial")
        session.control("reset", new_sim=sim, changes={"wizard": f"trial at step {self.step}"})
        session.control("step", steps=steps)
        with session.lock:
            done, diverged = session.sim.k, bool(session.sim.diverged)
        if session.sim is not sim or (done < steps and not diverged):
            raise SessionError(f"the trial was stopped at t = {done * sim.dt:.3f} s by another request: run it again")
        log, dt = whole_run(session, session.settings.session_log_budget)
        self.count += 1
        return T.run_metrics(log, dt, sim.config, diverged)


def _label(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k.removeprefix(T.A)} = {v:.4g}" for k, v in values.items() if isinstance(v, (int, float)))


def _needs_run(state: T.WizardState) -> None:
    if not state.step.needs_run:
        msg = f"step {state.current} reads the configuration only: use choose (the paper's values) instead"
        raise validation_error([{"loc": ("step",), "msg": msg, "type": "value_error"}])


@router.post("/{session_id}/wizard/trial", response_model=Wizard, response_model_exclude_unset=True)
@serialised
def trial(session: SessionDep, manager: ManagerDep, req: TrialRequest | None = None) -> dict[str, Any]:
    """Run one try of the current step (4-8) in the session from the step's start with
    ``values`` and record it, labelled with the values it was run with (the answer's ``trial``)."""
    req = req or TrialRequest()
    state = walk_of(session)
    _needs_run(state)
    if req.values:
        values = parse_params(req.values, ("body", "values"))
    else:
        cfg = live_config(session)
        values = {k: cfg[k] for k in state.step.unlocks}
    try:
        clean = state.clean(values, state.current)
        cfg = state.trial_config(clean)
    except ConfigError as exc:
        raise config_error(exc, ("body", "values")) from None
    metrics = SessionTrials(session, manager, state.current).metrics(cfg)
    tried = {k: cfg[k] for k in (*state.step.unlocks, *state.step.derived)}
    record = state.record(cfg, metrics, req.label or _label(tried))
    if req.keep:
        state.choose(clean)
    show_trial(session, record, tried)
    return view(state, session, record)


@router.post("/{session_id}/wizard/search", response_model=Wizard, response_model_exclude_unset=True)
@serialised
def search(session: SessionDep, manager: ManagerDep) -> dict[str, Any]:
    """Run the current step's trials for the student (steps 4-8, see the module docstring) and
    keep what the step's criterion keeps; the session shows the last trial."""
    state = walk_of(session)
    _needs_run(state)
    number = state.current
    walk = Walk(state, SEARCH, SessionTrials(session, manager, number), None, None)
    if number == 4:
        walk.step4()
    elif number == 8:
        walk.step8()
    else:
        walk.sweep(number, tuple(k for k in state.step.unlocks))
    state.current = number  # (the walk sets it; a search never moves the student on)
    last = state.history[-1]
    kept = state.chosen.get(number, {})
    show_trial(session, last, {k: kept.get(k, last.values.get(k)) for k in (*state.step.unlocks, *state.step.derived)})
    return view(state, session, last)
