"""Imports and one-moment exports: run a replay document or a preset file in a session; the
CSV and the replay document of the same control step in one bundle.

``POST /api/sessions/{id}/import`` takes either ``{"replay": <the lab's replay document>}``
or ``{"preset": {"name", "toml", "overwrite"}}``, validates it completely before touching
the session (a 422 names the field: ``config.<key>``, ``events[3].changes.<key>``,
``preset.name``...), then loads it and runs it: a replay document from t = 0 with its live
changes applied at their steps (so the run's log repeats the original's, byte for byte), a
preset file saved as this browser's import among the user's presets (``IWIP_DATA_DIR/presets``,
never the repository's: ``server/auth/owned_presets.py``, private, bounded per browser with
409/413) and loaded like any other.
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

from server.api.deps import JobsDep, ManagerDep, OwnerDep, SessionDep, SettingsDep
from server.api.models import ImportedSessionInfo
from server.api.validation import (
    CROSS_KEY_RULES,
    MAX_STEPS_PER_REQUEST,
    config_error,
    config_map_schema,
    exactly_one_schema,
    validation_error,
)
from server.auth import owned_presets
from server.jobs.heavy import iter_csv_offloaded
from server.jobs.reads import HeldStream, check_rows, take_slot
from server.jobs.systemcsv import table_header, table_system
from server.runs.recorder import refuse_missing, session_blocks, verify_session_rows
from server.sessions import budget, scenario
from server.sessions.session import Session
from server.settings import Settings
from sim_core import ConfigError, Simulation
from sim_core.config.presets import (
    PRESET_NAME,
    PresetError,
    is_builtin_preset,
    list_presets,
    parse_preset,
    user_presets_dir,
)
from sim_core.config.values import validate
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import REPLAY_VERSION, Event, replay_steps
from sim_core.model.actuator import command_unit

router = APIRouter(prefix="/api/sessions", tags=["import"])
MAX_REPLAY_STEPS = MAX_STEPS_PER_REQUEST * 100  # control steps of an imported replay document


class PresetUpload(BaseModel):
    """A preset file to add to the user's presets and run."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(
        ...,
        min_length=1,
        max_length=owned_presets.LABEL_MAX,
        description="the preset's label (its stored name adds a 128-bit key: server/auth/owned_presets.py)",
        json_schema_extra={"pattern": f"^{PRESET_NAME.pattern}$"},
    )
    toml: str = Field(
        ...,
        max_length=200_000,
        description="the preset file's text (TOML, as presets/*.toml): invalid TOML, an unknown or out-of-range "
        f"key: 422 naming it. {CROSS_KEY_RULES}",
    )
    overwrite: StrictBool = Field(default=False, description="replace your imported preset of the same label")


def _replay_schema(schema: dict[str, Any]) -> None:
    """``json_schema_extra`` of the replay document: its fields as :func:`parse_replay` checks
    them (a configuration map for ``config`` and each event's ``changes``); what JSON Schema
    cannot state (events in order, none after ``steps``; the configuration's rules between keys)
    is said in the descriptions."""
    events = {
        "type": "array",
        "description": "the run's live changes, in order of their steps, none after steps (422 naming the event)",
        "items": {
            "type": "object",
            "required": ["step", "kind", "changes"],
            "properties": {
                "step": {"type": "integer", "minimum": 0, "description": "control step it applies at"},
                "kind": {"enum": ["set", "push"]},
                "changes": config_map_schema(),
            },
        },
    }
    doc = {
        "type": "object",
        "required": ["version", "config"],
        "properties": {
            "version": {"const": REPLAY_VERSION, "description": "the replay document's format"},
            "config": config_map_schema(),
            "steps": {"type": "integer", "minimum": 0, "maximum": MAX_REPLAY_STEPS},
            "preset": {"anyOf": [{"type": "string", "maxLength": 200}, {"type": "null"}]},
            "reading": {"anyOf": [{"type": "string", "maxLength": 200}, {"type": "null"}]},
            "events": events,
        },
    }
    schema.pop("additionalProperties", None)
    schema["anyOf"] = [doc, {"type": "null"}]


class ImportRequest(BaseModel):
    """``POST /api/sessions/{id}/import``: exactly one of ``replay`` and ``preset``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=exactly_one_schema("replay", "preset"))
    replay: dict[str, Any] | None = Field(
        default=None, description="a replay document (GET .../config)", json_schema_extra=_replay_schema
    )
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
    if steps > MAX_REPLAY_STEPS:
        raise _fail((*where, "steps"), f"at most {MAX_REPLAY_STEPS} steps")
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


def _save_preset(up: PresetUpload, owner: str, settings: Settings) -> owned_presets.Imported:
    """Validate an uploaded preset and save it as the browser ``owner``'s import
    (``server/auth/owned_presets.py``: 409/413 beyond its quotas); returns what was saved."""
    where = ("body", "preset")
    if not PRESET_NAME.fullmatch(up.name) or len(up.name) > owned_presets.LABEL_MAX:
        raise _fail(
            (*where, "name"),
            f"invalid preset name {up.name!r}: letters, digits, '.', '-', '_' (at most {owned_presets.LABEL_MAX})",
        )
    if is_builtin_preset(up.name):
        raise _fail((*where, "name"), f"{up.name!r} is one of the paper's presets: choose another name")
    name = owned_presets.stored_name(owner, up.name)
    try:
        parse_preset(name, up.toml)
    except PresetError as exc:
        loc = (*where, "name") if exc.key == "name" else (*where, "toml", exc.key)
        raise _fail(loc, exc.message) from None
    try:
        saved = owned_presets.save(owner, up.name, up.toml, name, up.overwrite, settings)
    except owned_presets.LabelTakenError:
        raise _fail((*where, "name"), f"you have a preset {up.name!r} already: set overwrite to replace it") from None
    scenario.clear_cache()
    return saved


def _load(session: Session, manager: Any, sim: Simulation, events: list[Event], start: bool, what: str) -> None:
    others = [s for s in manager.sessions() if s is not session]
    budget.check_reservation(manager.settings, others, sim.dt, f"the imported {what}")
    session.control("pause", new_sim=sim, changes={"import": what})
    session.schedule(events)
    if start:
        session.control("start")


@router.post("/{session_id}/import", response_model=ImportedSessionInfo, response_model_exclude_unset=True)
def import_run(
    session: SessionDep, manager: ManagerDep, owner: OwnerDep, settings: SettingsDep, req: ImportRequest
) -> dict[str, Any]:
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
        saved = _save_preset(req.preset, owner, settings)
        name = saved.name
        with session.lock:
            reading = session.sim.reading
        try:
            sim = scenario.build_simulation(name, reading=reading)
        except ConfigError as exc:
            raise config_error(exc, ("body", "preset", "toml")) from None
        _load(session, manager, sim, [], req.start, "preset")
        path = str(user_presets_dir() / f"{name}.toml")
        what = {"kind": "preset", "name": name, "label": saved.label, "bytes": saved.size, "path": path}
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
    413 beyond ``IWIP_MAX_READ_ROWS`` rows. Rows the run library does not have: 410 (lost) or
    409 (not written yet) with their range, as ``export.csv``'s (a bundle is whole or refused)."""
    with session.lock:
        doc = session.replay_document()
        step = int(doc["steps"])
    refuse_missing(session, 0, step)
    with session.lock:
        dt, system = session.sim.dt, table_system(doc["config"])
        blocks = session_blocks(session, 0, step)  # rows older than the window: from the run library
    verify_session_rows(session, 0, step)  # a damaged stored part: 409 before the first byte
    moment = {"session": session.id, "step": step, "t": step * dt, "dt": dt}
    check_rows(step, settings.max_read_rows, f"session {session.id}'s bundle")
    slot = take_slot(jobs, step, Lo.N_L, "csv")

    def chunks() -> Iterator[bytes]:
        sink = _Sink()
        with zipfile.ZipFile(sink, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("moment.json", json.dumps(moment, indent=1))
            zf.writestr("replay.json", json.dumps(doc, indent=1))
            with zf.open("run.csv", "w", force_zip64=True) as f:
                f.write(table_header(system, command_unit(doc["config"])).encode("ascii"))
                for _first, rows in blocks:
                    for text in itertools.islice(iter_csv_offloaded(rows, 2000, system), 1, None):
                        f.write(text.encode("ascii"))
                        if sink.size > 1 << 20:  # hand over what is compressed so far
                            yield sink.take()
        yield sink.take()

    name = f"iwip-{session.id}-step{step}.zip"
    headers = {"Content-Disposition": f'attachment; filename="{name}"', "X-IWIP-Step": str(step)}
    return HeldStream(chunks(), jobs, slot, media_type="application/zip", headers=headers)
