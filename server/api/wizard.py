"""The 8-step tuning wizard of a session, and the automatic tuner run in the background.

The wizard's state (``sim_core.tuning.steps.WizardState``: current step, values kept at each
step, every try) lives on the server, one per session, so it survives a page reload and
two sessions tune independently. The live readout judges the session's own run (its log
since the last reset and its configuration) by the current step's criterion; ``evaluate``
records that run as a try, so that steps 5-7 show the trend of settling time, ISE and
chattering over the tries. "Tune for me" runs ``sim_core.tuning.autotune`` in a child process
(``server/jobs/tuner.py``) so the live loop never stalls.

Times in s, angles in rad, torques in N m, q1 in its system's unit (the TORA's in m; see ``docs/api.md``).
On the TORA and the Acrobot the walk passes over the steps that do not apply (``skipped``: step 4).
"""

from __future__ import annotations

import functools
import re
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, status
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field, StrictBool

from server.api.deps import JobsDep, ManagerDep, SessionDep
from server.api.tool_models import SavedPreset, Wizard
from server.api.tool_models import TuneJob as TuneJobAnswer
from server.api.validation import config_error, parse_params, validation_error
from server.jobs.tuner import TuneJob
from server.runs.recorder import whole_run
from server.sessions import budget, scenario
from server.sessions.errors import SessionError
from server.sessions.notices import Deleted
from server.sessions.session import Session
from sim_core import ConfigError, Simulation
from sim_core.config.presets import PresetError, is_builtin_preset, list_presets, load_preset, user_presets_dir
from sim_core.config.readings import BASELINE_READING
from sim_core.config.values import to_json
from sim_core.tuning import steps as T
from sim_core.tuning.class_one import steps_json_for

router = APIRouter(prefix="/api/sessions", tags=["wizard"])

PRESET_NAME = re.compile(r"^[a-z0-9][a-z0-9-]{0,40}$")
WIZARD_MARK = "# written by the IWIP Lab tuning wizard"  # first line of a preset the wizard saved

_lock = threading.Lock()
# keyed by the Session object: a deleted session's walk goes with it, a new session of the same id starts afresh
_walks: weakref.WeakKeyDictionary[Session, T.WizardState] = weakref.WeakKeyDictionary()
_jobs: weakref.WeakKeyDictionary[Session, TuneJob] = weakref.WeakKeyDictionary()
_walk_locks: weakref.WeakKeyDictionary[Session, threading.Lock] = weakref.WeakKeyDictionary()
# the verdict of each step when the walk left it ({step: {"met", "explanation"}}): an unmet step stays unmet
_verdicts: weakref.WeakKeyDictionary[Session, dict[int, dict[str, Any]]] = weakref.WeakKeyDictionary()


@dataclass
class Shown:
    """The wizard's trial a session's run is (``server/api/wizard_trials.py``): its simulation
    (weakly held), its step count when it ended, its recorded try, and the values leaving the
    step keeps (the try's, or those a search kept)."""

    sim: weakref.ref[Simulation]
    steps: int
    record: T.TryRecord
    keep: dict[str, Any]


_shown: weakref.WeakKeyDictionary[Session, Shown] = weakref.WeakKeyDictionary()


def show_trial(session: Session, record: T.TryRecord, keep: dict[str, Any]) -> None:
    """The session's run (just ended) is the trial ``record``: the wizard shows its verdict."""
    with _lock:
        _shown[_key(session)] = Shown(weakref.ref(session.sim), session.sim.k, record, keep)


def shown_trial(state: T.WizardState, session: Session) -> Shown | None:
    """The trial the session's run still is at the current step (not run on, reset or edited since), or None."""
    shown = _shown.get(_key(session))
    if shown is None or shown.sim() is not session.sim or session.sim.k != shown.steps:
        return None
    if shown.record.step != state.current or not any(h is shown.record for h in state.history):
        return None
    if any(shown.record.values.get(k) != session.sim.config.get(k) for k in shown.record.values):
        return None  # a slider moved since: the live readout speaks again
    return shown


def _key(session: Session) -> Session:
    """The registries' key of a session: the session itself (weakly held)."""
    return session


def serialised(fn: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
    """Run a request on a session's walk under that walk's lock (one change at a time)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> dict[str, Any]:
        key = _key(kwargs["session"])
        with _lock:
            lock = _walk_locks.setdefault(key, threading.Lock())
        with lock:
            return fn(*args, **kwargs)

    return wrapper


# ------------------------------------------------------------------ request models
class StartRequest(BaseModel):
    """``PUT .../wizard``: start a fresh walk on ``preset`` (default: the session's)."""

    model_config = ConfigDict(extra="forbid")
    preset: str | None = Field(
        default=None,
        description="preset to tune (GET /api/presets; default: the session's, and when the session has no preset, "
        "an imported replay's configuration: 422, name one)",
    )
    apply: StrictBool = Field(
        default=True, description="load the walk's configuration into the session (restarts its log)"
    )


class ChooseRequest(BaseModel):
    """``POST .../wizard/choose``: values of the current step's keys, or the step's prescribed ones."""

    model_config = ConfigDict(extra="forbid")
    values: dict[str, Any] | None = Field(default=None, description="dotted keys the current step unlocks")
    prescribed: StrictBool = Field(default=False, description="steps 1-3: take the values the paper prescribes")
    apply: StrictBool = Field(default=True, description="also set them live in the session")


class EvaluateRequest(BaseModel):
    """``POST .../wizard/evaluate``: record the session's run as a try at the current step."""

    model_config = ConfigDict(extra="forbid")
    label: str = Field(default="", max_length=80)


class SaveRequest(BaseModel):
    """``POST .../wizard/save``: write the kept values as a new preset."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., pattern=PRESET_NAME.pattern, description="file name without .toml")
    title: str | None = Field(default=None, max_length=200)
    description: str = Field(default="", max_length=2000)
    overwrite: StrictBool = Field(
        default=False, description="replace a preset this wizard saved before (never a paper's)"
    )


class TuneRequest(BaseModel):
    """``POST .../tune``: run the automatic tuner on the session's preset."""

    model_config = ConfigDict(extra="forbid")
    budget: Literal["quick", "full"] = Field(default="quick", description="the tuner's budget")
    seed: int = Field(default=0, ge=0, le=2**31 - 1)
    compare: StrictBool = Field(
        default=False, description="also compare with the preset's gains on held-out seeds (slower)"
    )


# ------------------------------------------------------------------ helpers
def walk_of(session: Session) -> T.WizardState:
    """The session's walk (a 409 :class:`SessionError` before one is started)."""
    state = _walks.get(_key(session))
    if state is None:
        raise SessionError(f"session {session.id!r} has no wizard: PUT /api/sessions/{session.id}/wizard starts one")
    return state


def live_config(session: Session) -> dict[str, Any]:
    """The session's configuration with its pending (next-reset) values on top."""
    with session.lock:
        return {**session.sim.config, **session.sim.pending}


def readout(state: T.WizardState, session: Session) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The current step's verdict on the session's run now, and its metrics: the recorded verdict
    of the trial the run is (:func:`shown_trial`), else the live one (not recorded), which says
    when the run cannot speak for the values in the sliders (it fell, or they changed during it)."""
    shown = shown_trial(state, session)
    if shown is not None and shown.record.readout is not None:
        return shown.record.readout.to_json(), shown.record.metrics
    cfg = live_config(session)
    metrics = None
    if state.step.needs_run:
        log, dt = whole_run(session, session.settings.session_log_budget)
        with session.lock:
            diverged = bool(session.sim.diverged)
        metrics = T.run_metrics(log, dt, cfg, diverged)
    ro = state.step.criterion(cfg, metrics, state.history).to_json()
    if state.step.needs_run:
        ro["explanation"] = _live_note(state, session) + ro["explanation"]
    return ro, metrics


def _changed_during_run(state: T.WizardState, session: Session) -> str:
    """The step's values the session's run began with, where they changed during it ("" if none did)."""
    with session.lock:
        start, now = session.sim.reset_config, session.sim.config
    changed = [k for k in state.step.unlocks if start.get(k) != now.get(k)]
    return ", ".join(f"{k.removeprefix(T.A)} = {start.get(k)}" for k in changed)


def _live_note(state: T.WizardState, session: Session) -> str:
    """What the live readout cannot vouch for: values of the step changed during the run, a fall."""
    with session.lock:
        fallen_t = session.fallen.fallen_t if session.fallen.fallen else None
    was = _changed_during_run(state, session)
    if was:
        return f"This run began with {was} and the values changed during it: Run a trial judges them from t = 0. "
    if fallen_t is not None:
        return f"The pendulum fell at t = {fallen_t:.3g} s: Run a trial starts again from t = 0 (a reset). "
    return ""


def view(state: T.WizardState, session: Session, recorded: T.TryRecord | None = None) -> dict[str, Any]:
    """The wizard's JSON view (see ``docs/api.md``): the live readout, or the ``recorded`` try's."""
    st = state.step
    if recorded is not None and recorded.readout is not None:
        ro, metrics = recorded.readout.to_json(), recorded.metrics
    else:
        ro, metrics = readout(state, session)
    ro = {**ro, "units": T.units_of(ro["values"], state.system)}
    shown = shown_trial(state, session)
    trial = recorded or (shown.record if shown is not None else None)
    cfg = live_config(session)
    tries = [_with_units(h.to_json(), state.system) for h in state.history if h.step == state.current]
    return T.jsonable(
        {
            "active": True,
            "session": session.id,
            "preset": state.preset,
            "system": state.system,
            "current": state.current,
            "step": st.to_json(),
            "steps": steps_json_for(state.system),
            "skipped": {str(n): why for n, why in state.skipped().items()},
            "unlocked": list(st.unlocks),
            "derived": list(st.derived),
            "locked": list(state.locked()),
            "values": {k: cfg.get(k) for k in T.TUNED_KEYS},
            "prescribed": to_json(T.prescribed_values(state.current, cfg)),
            "chosen": {str(n): to_json(v) for n, v in sorted(state.chosen.items())},
            "tries": tries,
            "history_length": len(state.history),
            "readout": ro,
            "verdicts": {str(n): v for n, v in sorted(_verdicts.get(_key(session), {}).items())},
            "metrics": metrics,
            "run": {"t": session.sim.t, "state": session.state},
            "trial": None if trial is None else {"label": trial.label, "values": to_json(trial.values)},
        }
    )


def _with_units(try_json: dict[str, Any], system: str = "iwip") -> dict[str, Any]:
    """A try's JSON with ``units``: the unit of each of its values (dotted keys) and metrics, and
    its readout's (:func:`sim_core.tuning.units.units_of`; q1's in ``system``'s unit)."""
    ro = try_json["readout"]
    if ro is not None:
        ro = {**ro, "units": T.units_of(ro["values"], system)}
    units = T.units_of({**try_json["values"], **(try_json["metrics"] or {})}, system)
    return {**try_json, "readout": ro, "units": units}


def _apply(session: Session, values: dict[str, Any]) -> None:
    if values:
        try:
            session.set_params(values)
        except ConfigError as exc:
            raise config_error(exc, ("body", "values")) from None


def _keep_current(state: T.WizardState, session: Session) -> None:
    """Before leaving a step, keep its values: steps 5-7 the criterion's kept try, else the session's."""
    st = state.step
    cfg = live_config(session)
    values = {k: cfg[k] for k in st.unlocks}
    shown = shown_trial(state, session)
    if shown is not None:  # the trial shown, or what the search that ran it kept
        values = {k: shown.keep.get(k, values[k]) for k in st.unlocks}
    if st.number in (5, 6, 7):
        ro, _ = readout(state, session)
        keep = ro["values"].get("keep")
        if isinstance(keep, dict) and keep:
            values = {k: keep.get(k.removeprefix(T.A), values[k]) for k in st.unlocks}
    state.choose(values)


# ------------------------------------------------------------------ the wizard
@router.get("/{session_id}/wizard", response_model=Wizard, response_model_exclude_unset=True)
def get_wizard(session: SessionDep) -> dict[str, Any]:
    """The session's wizard: current step, locks, kept values, tries and the live readout;
    ``{"active": false, "steps": [...]}`` before a walk was started."""
    state = _walks.get(_key(session))
    if state is None:
        system = str(session.sim.config["system.name"])
        return {"active": False, "session": session.id, "steps": T.jsonable(steps_json_for(system))}
    return view(state, session)


@router.put("/{session_id}/wizard", response_model=Wizard, response_model_exclude_unset=True)
@serialised
def start_wizard(session: SessionDep, manager: ManagerDep, req: StartRequest | None = None) -> dict[str, Any]:
    """Start a fresh walk at step 1 on ``preset`` (default: the session's); with ``apply``
    the session runs the walk's configuration (its controller becomes the ASTW)."""
    req = req or StartRequest()
    name = req.preset or session.sim.preset
    if name is None:
        raise validation_error(
            [{"loc": ("preset",), "msg": "the session has no preset: name one", "type": "value_error"}]
        )
    if name not in list_presets():
        raise validation_error([{"loc": ("preset",), "msg": f"unknown preset {name!r}", "type": "value_error"}])
    try:
        state = T.WizardState.for_preset(name, reading=session.sim.reading or BASELINE_READING)
    except PresetError as exc:
        raise config_error(ConfigError("preset", exc.message)) from None
    if req.apply:
        new_sim = Simulation(state.config(), preset=name, reading=session.sim.reading)
        others = [s for s in manager.sessions() if s is not session]
        budget.check_reservation(manager.settings, others, new_sim.dt, "the wizard's configuration")
        session.control("reset", new_sim=new_sim, changes={"wizard": "start"})
    with _lock:
        _walks[_key(session)] = state
        _verdicts[_key(session)] = {}
    return view(state, session)


@router.delete("/{session_id}/wizard", status_code=status.HTTP_204_NO_CONTENT)
def end_wizard(session: SessionDep) -> Response:
    """End the walk (the page unlocks every slider); the session keeps running as it is."""
    with _lock:
        _walks.pop(_key(session), None)
        _verdicts.pop(_key(session), None)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post("/{session_id}/wizard/choose", response_model=Wizard, response_model_exclude_unset=True)
@serialised
def choose(session: SessionDep, req: ChooseRequest) -> dict[str, Any]:
    """Keep values at the current step (only its unlocked keys: a locked key is a 422
    naming it) and, with ``apply``, set them live in the session."""
    state = walk_of(session)
    if req.prescribed:
        values = T.prescribed_values(state.current, live_config(session))
        if not values:
            raise validation_error(
                [{"loc": ("prescribed",), "msg": f"step {state.current} prescribes no values", "type": "value_error"}]
            )
    elif req.values:
        values = parse_params(req.values, ("body", "values"))
    else:
        raise validation_error([{"loc": ("values",), "msg": "give values or prescribed: true", "type": "value_error"}])
    try:
        clean = state.choose(values)
    except ConfigError as exc:
        raise config_error(exc, ("body", "values")) from None
    if req.apply:
        _apply(session, clean)
    return view(state, session)


@router.post("/{session_id}/wizard/next", response_model=Wizard, response_model_exclude_unset=True)
@serialised
def next_step(session: SessionDep) -> dict[str, Any]:
    """Keep the current step's values (steps 5-7: the criterion's kept try), record whether the
    step was met when it was left (``verdicts``: an unmet step stays marked unmet), and go on."""
    state = walk_of(session)
    ro, _ = readout(state, session)
    with _lock:
        verdicts = _verdicts.setdefault(_key(session), {})
    verdicts[state.current] = {"met": bool(ro["met"]), "explanation": ro["explanation"]}
    _keep_current(state, session)
    state.next()
    return view(state, session)


@router.post("/{session_id}/wizard/back", response_model=Wizard, response_model_exclude_unset=True)
@serialised
def back_step(session: SessionDep) -> dict[str, Any]:
    """Go back one step (the values kept later stay recorded)."""
    state = walk_of(session)
    state.back()
    return view(state, session)


@router.post("/{session_id}/wizard/evaluate", response_model=Wizard, response_model_exclude_unset=True)
@serialised
def evaluate(session: SessionDep, req: EvaluateRequest | None = None) -> dict[str, Any]:
    """Record the session's run (every row since the last reset, the older ones from the run
    library) as a try at the current step (409 if the step's values changed during the run: a
    try carries the values it was run with);
    the answer's ``tries`` list every try of the step with its metrics and verdict."""
    state = walk_of(session)
    req = req or EvaluateRequest()
    cfg = live_config(session)
    with session.lock:
        diverged = bool(session.sim.diverged)
    if state.step.needs_run:
        log, dt = whole_run(session, session.settings.session_log_budget)
        if log.shape[0] == 0:
            raise SessionError(f"step {state.current} judges a run: start the session first")
        was = _changed_during_run(state, session)
        if was:  # a try carries the values it was run with, never ones set halfway through
            raise SessionError(f"this run began with {was}, changed since: run a trial (POST .../wizard/trial) instead")
        rec = state.evaluate(cfg, log, dt, diverged, req.label)
    else:
        rec = state.evaluate(cfg, None, None, False, req.label)
    return view(state, session, rec)


@router.post(
    "/{session_id}/wizard/save",
    status_code=status.HTTP_201_CREATED,
    response_model=SavedPreset,
    response_model_exclude_unset=True,
)
@serialised
def save(session: SessionDep, req: SaveRequest) -> dict[str, Any]:
    """Write the walk's kept values as the preset ``name`` in the user's presets folder
    (``IWIP_DATA_DIR/presets``, never the repository's). A paper's preset is never shadowed;
    one this wizard saved is replaced only with ``overwrite``."""
    state = walk_of(session)
    path = user_presets_dir() / f"{req.name}.toml"
    if is_builtin_preset(req.name) or path.exists():
        ours = not is_builtin_preset(req.name) and path.read_text(encoding="utf-8").startswith(WIZARD_MARK)
        if not ours:
            raise validation_error(
                [
                    {
                        "loc": ("name",),
                        "msg": f"{req.name!r} is one of the paper's presets: choose another name",
                        "type": "value_error",
                    }
                ]
            )
        if not req.overwrite:
            raise validation_error(
                [
                    {
                        "loc": ("name",),
                        "msg": f"preset {req.name!r} exists: set overwrite to replace it",
                        "type": "value_error",
                    }
                ]
            )
    text = _preset_text(state, req.title, req.description)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    scenario.clear_cache()  # a replaced preset: its scenario values change
    try:
        load_preset(req.name)
    except PresetError as exc:  # never leave a preset behind that does not load
        path.unlink(missing_ok=True)
        raise config_error(ConfigError("name", f"the saved preset does not load: {exc.message}")) from None
    return {"name": req.name, "path": str(Path(path).resolve()), "toml": text}


def _preset_text(state: T.WizardState, title: str | None, description: str) -> str:
    base_title = load_preset(state.preset).title if state.preset else "custom scenario"
    title = title or f"{base_title}, tuned with the 8-step wizard"
    description = description or f"Preset {state.preset} with the ASTW gains kept at each step of the 8-step wizard."
    try:
        return f"{WIZARD_MARK}\n" + state.preset_toml(title, description)
    except ConfigError as exc:
        raise config_error(exc) from None


@router.get(
    "/{session_id}/wizard/export", response_class=Response, responses={200: {"content": {"application/toml": {}}}}
)
def export(
    session: SessionDep,
    name: Annotated[str, Query(pattern=PRESET_NAME.pattern, description="file name without .toml")] = "tuned",
) -> Response:
    """The walk's preset TOML as a download (``name``.toml); nothing is written on the server."""
    state = walk_of(session)
    text = _preset_text(state, None, "")
    return Response(
        text, media_type="application/toml", headers={"Content-Disposition": f'attachment; filename="{name}.toml"'}
    )


# ------------------------------------------------------------------ the automatic tuner
@router.post(
    "/{session_id}/tune",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=TuneJobAnswer,
    response_model_exclude_unset=True,
)
def start_tune(session: SessionDep, jobs: JobsDep, req: TuneRequest | None = None) -> dict[str, Any]:
    """Start the automatic 8-step tuner on the session's preset in a background process
    (409 while one runs for this session, 429 with ``Retry-After`` when the server runs its
    maximum of headless jobs); poll ``GET .../tune`` for progress and result."""
    req = req or TuneRequest()
    preset = session.sim.preset
    if preset is None:
        raise SessionError(f"session {session.id!r} runs no preset: load one to tune it")
    with _lock:
        job = _jobs.get(_key(session))
        if job is not None and job.active:
            raise SessionError(f"session {session.id!r} is already tuning (DELETE .../tune cancels it)")
        slot = jobs.acquire("tune", session.id)
        job = TuneJob(preset, req.seed, req.budget, req.compare, reading=session.sim.reading or BASELINE_READING)
        remove = session.add_listener(lambda _sid, notice: job.cancel() if isinstance(notice, Deleted) else None)

        def finished() -> None:
            remove()
            jobs.release(slot)

        job.on_finish = finished
        slot.on_stop = job.terminate
        try:
            job.start()
        except BaseException:
            finished()
            raise
        _jobs[_key(session)] = job
    return job.to_json()


@router.get("/{session_id}/tune", response_model=TuneJobAnswer, response_model_exclude_unset=True)
def get_tune(session: SessionDep) -> dict[str, Any]:
    """The tuner job's state (``idle`` before any), progress and, once ``done``, its result."""
    job = _jobs.get(_key(session))
    if job is None:
        return {"state": "idle", "progress": None, "result": None, "error": None}
    return job.to_json()


@router.delete("/{session_id}/tune", response_model=TuneJobAnswer, response_model_exclude_unset=True)
def cancel_tune(session: SessionDep) -> dict[str, Any]:
    """Cancel a running tuner (it stops before its next try)."""
    job = _jobs.get(_key(session))
    if job is None or not job.active:
        raise SessionError(f"session {session.id!r} is not tuning")
    job.cancel()
    return job.to_json()
