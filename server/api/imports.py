"""Imports and one-moment exports: run a replay document or a preset file in a session; the
CSV and the replay document of the same control step in one bundle.

``POST /api/sessions/{id}/import`` takes either ``{"replay": <the lab's replay document>}``
or ``{"preset": {"name", "toml", "overwrite"}}``, validates it completely before touching
the session (a 422 names the field: ``config.<key>``, ``events[3].changes.<key>``,
``preset.name``...), then loads it and runs it: a replay document from t = 0 with its live
changes applied at their steps (so the run's log repeats the original's, byte for byte), a
preset file saved among the user's presets (``IWIP_DATA_DIR/presets``, never the
repository's) and loaded like any other.
"""

from __future__ import annotations

import itertools
import json
import zipfile
from collections.abc import Iterator
from typing import Any

from fastapi import APIRouter
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field, StrictBool

from server.api.deps import JobsDep, ManagerDep, SessionDep, SettingsDep
from server.api.models import ImportedSessionInfo
from server.api.validation import MAX_STEPS_PER_REQUEST, config_error, validation_error
from server.jobs.heavy import iter_csv_offloaded
from server.jobs.reads import HeldStream, check_rows, take_slot
from server.runs.recorder import session_blocks
from server.sessions import budget, scenario
from server.sessions.session import Session
from sim_core import ConfigError, Simulation
from sim_core.config.presets import PresetError, is_builtin_preset, list_presets, parse_preset, user_presets_dir
from sim_core.config.values import validate
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import REPLAY_VERSION, Event, replay_steps
from sim_core.io.logcsv import header

router = APIRouter(prefix="/api/sessions", tags=["import"])


class PresetUpload(BaseModel):
    """A preset file to add to the user's presets and run."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., min_length=1, max_length=80, description="preset name (the file's stem)")
    toml: str = Field(..., max_length=200_000, description="the preset file's text (TOML, as presets/*.toml)")
    overwrite: StrictBool = Field(default=False, description="replace a preset of the same name you saved before")


class ImportRequest(BaseModel):
    """``POST /api/sessions/{id}/import``: exactly one of ``replay`` and ``preset``."""

    model_config = ConfigDict(extra="forbid")
    replay: dict[str, Any] | None = Field(default=None, description="a replay document (GET .../config)")
    preset: PresetUpload | None = None
    start: StrictBool = Field(default=True, description="run it at once")


class _Sink:
    """A write-only byte sink without ``tell``: zipfile then writes a streamable archive."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0

    def write(self, data: bytes) -> int:
        self.parts.append(bytes(data))
        self.size += len(data)
        return len(data)

    def flush(self) -> None:
        """Nothing buffered here."""

    def close(self) -> None:
        """Nothing to release."""

    def take(self) -> bytes:
        """Everything written since the last call."""
        out = b"".join(self.parts)
        self.parts, self.size = [], 0
        return out


def _fail(loc: tuple[str | int, ...], msg: str) -> Exception:
    return validation_error([{"loc": loc, "msg": msg, "type": "value_error"}], ())


def parse_replay(doc: dict[str, Any]) -> tuple[Simulation, list[Event]]:
    """A replay document as (its simulation at t = 0, its events); raises a 422 naming the field."""
    where = ("body", "replay")
    if doc.get("version") != REPLAY_VERSION:
        raise _fail(
            (*where, "version"), f"unsupported replay version {doc.get('version')!r} (expected {REPLAY_VERSION})"
        )
    config = doc.get("config")
    if not isinstance(config, dict):
        raise _fail((*where, "config"), "missing or not an object")
    try:
        steps = replay_steps(doc)
    except ConfigError as exc:
        raise _fail((*where, "steps"), exc.message) from None
    if steps > MAX_STEPS_PER_REQUEST * 100:
        raise _fail((*where, "steps"), f"at most {MAX_STEPS_PER_REQUEST * 100} steps")
    preset = doc.get("preset")
    reading = doc.get("reading")
    if preset is not None and (not isinstance(preset, str) or preset not in list_presets()):
        preset = None  # a preset this lab does not have: the configuration says everything
    if reading is not None and not isinstance(reading, str):
        raise _fail((*where, "reading"), "expected a reading's name or null")
    try:
        sim = Simulation(config, preset=preset, reading=reading)
    except ConfigError as exc:
        raise config_error(exc, (*where, "config")) from None
    raw = doc.get("events", [])
    if not isinstance(raw, list):
        raise _fail((*where, "events"), "expected a list of events")
    events: list[Event] = []
    last = 0
    for i, e in enumerate(raw):
        at = (*where, "events", i)
        if not isinstance(e, dict) or not isinstance(e.get("changes"), dict):
            raise _fail(at, "expected {step, t, kind, changes}")
        step, kind = e.get("step"), e.get("kind")
        if isinstance(step, bool) or not isinstance(step, int) or not last <= step <= steps:
            raise _fail((*at, "step"), f"expected a whole number in [{last}, {steps}] (events in order), got {step!r}")
        if kind not in ("set", "push"):
            raise _fail((*at, "kind"), f"expected 'set' or 'push', got {kind!r}")
        changes: dict[str, Any] = {}
        for key, value in e["changes"].items():
            try:
                changes[key] = validate(key, value)
            except ConfigError as exc:
                raise _fail((*at, "changes", exc.key), exc.message) from None
        last = step
        events.append(Event(step, step * sim.dt, kind, changes))
    return sim, events


def _save_preset(up: PresetUpload) -> str:
    """Validate and write an uploaded preset into the user's presets; returns its name."""
    where = ("body", "preset")
    try:
        parse_preset(up.name, up.toml)
    except PresetError as exc:
        loc = (*where, "name") if exc.key == "name" else (*where, "toml", exc.key)
        raise _fail(loc, exc.message) from None
    path = user_presets_dir() / f"{up.name}.toml"
    if is_builtin_preset(up.name):
        raise _fail((*where, "name"), f"{up.name!r} is one of the paper's presets: choose another name")
    if path.exists() and not up.overwrite:
        raise _fail((*where, "name"), f"you have a preset {up.name!r} already: set overwrite to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(up.toml, encoding="utf-8")
    tmp.replace(path)
    scenario.clear_cache()
    return up.name


def _load(session: Session, manager: Any, sim: Simulation, events: list[Event], start: bool, what: str) -> None:
    others = [s for s in manager.sessions() if s is not session]
    budget.check_reservation(manager.settings, others, sim.dt, f"the imported {what}")
    session.control("pause", new_sim=sim, changes={"import": what})
    session.schedule(events)
    if start:
        session.control("start")


@router.post("/{session_id}/import", response_model=ImportedSessionInfo, response_model_exclude_unset=True)
def import_run(session: SessionDep, manager: ManagerDep, req: ImportRequest) -> dict[str, Any]:
    """Load a replay document or a preset file into the session and run it (see the module
    docstring); the answer is the SessionInfo, with ``imported`` saying what was loaded."""
    if (req.replay is None) == (req.preset is None):
        raise _fail(("body",), "give exactly one of replay and preset")
    if req.replay is not None:
        sim, events = parse_replay(req.replay)
        _load(session, manager, sim, events, req.start, "replay")
        what: dict[str, Any] = {"kind": "replay", "events": len(events), "steps": replay_steps(req.replay)}
    else:
        assert req.preset is not None
        name = _save_preset(req.preset)
        with session.lock:
            reading = session.sim.reading
        try:
            sim = scenario.build_simulation(name, reading=reading)
        except ConfigError as exc:
            raise config_error(exc, ("body", "preset", "toml")) from None
        _load(session, manager, sim, [], req.start, "preset")
        what = {"kind": "preset", "name": name, "path": str(user_presets_dir() / f"{name}.toml")}
    return {**session.info(), "imported": what}


@router.get(
    "/{session_id}/bundle.zip",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/zip": {}}}},
)
def bundle(session: SessionDep, settings: SettingsDep, jobs: JobsDep) -> StreamingResponse:
    """The run's CSV and its replay document **of the same control step**, in one zip:
    ``run.csv`` (every row up to that step), ``replay.json`` (``steps`` = that step) and
    ``moment.json`` (``{"step", "t", "session"}``); the run may go on meanwhile. The CSV has the
    bytes of ``export.csv``, ``replay.json`` repeats it with ``iwip-lab simulate --replay``.
    A heavy read (``server/jobs/reads.py``): a job slot when large (429 at ``IWIP_MAX_JOBS``),
    413 beyond ``IWIP_MAX_READ_ROWS`` rows."""
    with session.lock:
        dt = session.sim.dt
        doc = session.replay_document()
        step = int(doc["steps"])
        blocks = session_blocks(session, 0, step)  # rows older than the window: from the run library
    moment = {"session": session.id, "step": step, "t": step * dt, "dt": dt}
    check_rows(step, settings.max_read_rows, f"session {session.id}'s bundle")
    slot = take_slot(jobs, step, Lo.N_L, "csv")

    def chunks() -> Iterator[bytes]:
        sink = _Sink()
        with zipfile.ZipFile(sink, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("moment.json", json.dumps(moment, indent=1))
            zf.writestr("replay.json", json.dumps(doc, indent=1))
            with zf.open("run.csv", "w", force_zip64=True) as f:
                f.write(header().encode("ascii"))
                for _first, rows in blocks:
                    for text in itertools.islice(iter_csv_offloaded(rows, chunk_rows=2000), 1, None):
                        f.write(text.encode("ascii"))
                        if sink.size > 1 << 20:  # hand over what is compressed so far
                            yield sink.take()
        yield sink.take()

    name = f"iwip-{session.id}-step{step}.zip"
    headers = {"Content-Disposition": f'attachment; filename="{name}"', "X-IWIP-Step": str(step)}
    return HeldStream(chunks(), jobs, slot, media_type="application/zip", headers=headers)
