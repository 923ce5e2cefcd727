"""Response models of the lab's routes (``docs/api.md`` names them): what ``/openapi.json``
documents for every answer, checked by FastAPI on the way out.

The routes still build their answers as dicts (``Session.info()``, ``RunLibrary``...); these
models type them without changing a byte of the JSON: the fields are in the order the
handlers write them, integers stay integers (``int | float`` where a value may be either),
and the routes serialise with ``response_model_exclude_unset`` so that a key the handler does
not write is not added. Open mappings keyed by configuration keys (``config``, ``pending``,
``changes``...) are ``dict[str, Any]`` fields. The tools' answers (wizard, tuner, compare,
ghosts, analysis) are in :mod:`server.api.tool_models`.

Units are SI: times in s, angles in rad, torques in N m, forces in N.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

Number = int | float  # a JSON number kept as the handler wrote it (pydantic would turn 1 into 1.0 for float)
ConfigMap = dict[str, Any]  # dotted configuration keys -> JSON values (``iwip-lab params``)


class ErrorMessage(BaseModel):
    """Every refusal but a validation error (400, 401, 403, 404, 409, 410, 413, 429, 503), and the C
    export's failed verification (500)."""

    detail: str = Field(description="what was refused and why; the offending key is named")
    estimate: dict[str, Any] = Field(
        default_factory=dict,
        description="budget refusals (409) only: rows, bytes, budget, row_bytes... (server/sessions/budget.py)",
    )
    missing: dict[str, Any] = Field(
        default_factory=dict,
        description="exports of rows the run library does not have (409, 410) only: first_step, stop_step, "
        "t0, t1 (s), lost",
    )
    run: str | None = Field(default=None, description="a damaged run's refusal (409) only: the run's id")
    delete: str | None = Field(default=None, description="a damaged run's refusal (409) only: the request deleting it")


class Health(BaseModel):
    """``GET /api/health``: the process is alive."""

    status: str = Field(description='always "ok" (the process answers)')
    sessions: int = Field(description="sessions this process holds")
    version: str
    runlib: str = Field(default="off", description="the run library: ok, degraded (its writes fail now) or off")
    runlib_error: str | None = Field(default=None, description="degraded only: why the writes fail")
    runlib_failing_since: float | None = Field(default=None, description="degraded only: since when, Unix s")
    runlib_held_bytes: int | None = Field(
        default=None, description="degraded only: bytes of rows held in memory for the library, B"
    )


class PresetSummary(BaseModel):
    """One preset of ``GET /api/presets``."""

    name: str
    title: str
    description: str
    controller: str = Field(description="the preset's controller.name")
    variants: list[str] = Field(description="labels of the preset's variants (the paper's sweep points), 0-based")


class ReadingRule(BaseModel):
    """One rule of a reading: the presets it applies to and its overrides with their sources."""

    presets: list[str]
    exclude: list[str]
    set: ConfigMap = Field(description="configuration key -> value")
    source: dict[str, str] = Field(description="configuration key -> where the value comes from")


class ReadingSummary(BaseModel):
    """One reading of ``GET /api/readings`` (a named set of overrides where the paper is silent)."""

    name: str
    title: str
    rationale: str
    default: bool = Field(description="the reading sessions get when none is named")
    rules: list[ReadingRule]


class ParamSpec(BaseModel):
    """One configuration key (``sim_core.config.schema.ParamSpec``); infinite bounds are null,
    an infinite default is ``"inf"``/``"-inf"``."""

    key: str
    kind: str = Field(description="float, int, bool or choice")
    default: Any
    description: str
    unit: str
    symbol: str
    minimum: Number | None
    maximum: Number | None
    choices: list[str]
    nullable: bool = Field(description="null means: derive it (e.g. plant.I from the physical parameters)")
    log_scale: bool
    tuning_steps: list[int] = Field(description="steps (1-8) of the paper's tuning algorithm that set the key")
    live: bool = Field(description="false: applies at the next reset (comes back under pending)")


class ControllerSchema(BaseModel):
    """One controller of ``GET /api/controllers`` with the spec of each of its gains."""

    name: str
    title: str
    description: str
    params: list[ParamSpec]


class Event(BaseModel):
    """A change at a control step: ``set`` and ``push`` are the simulation's, ``control`` the session's."""

    step: int
    t: float = Field(description="s")
    kind: str = Field(description="set, push or control")
    changes: dict[str, Any]


class Status(BaseModel):
    """The run's status (the stream's Status object); a non-finite number is null."""

    t: float | None = Field(description="simulation time reached, s")
    step: int | None
    state: str = Field(description="running, paused or diverged")
    speed: float | None = Field(description="set speed factor")
    rtf: float | None = Field(description="achieved real-time factor over the last second")
    lag: float | None = Field(description="s of wall clock the simulation trailed after the last tick")
    jitter: float | None = Field(description="s the last tick woke up late")
    resyncs: int | None
    saturated: bool | None
    reason: str | None = Field(description="why it is not running on its own, or null")
    diverged_t: float | None = Field(description="s")
    fallen: bool | None
    fallen_t: float | None = Field(description="s")
    clients: int | None = Field(description="stream clients reading")
    metrics: dict[str, Number | None] = Field(description='sim_core.metrics over the run; {"samples": 0} before a step')


class GainsOrigin(BaseModel):
    """Where the controller's gains come from."""

    controller: str
    origin: str = Field(description="paper, lab, untuned or none")
    sources: dict[str, str] = Field(description="gain key -> its source")
    text: str


class SessionInfo(BaseModel):
    """A session: identity, the Status, its configuration and scenario."""

    id: str
    preset: str | None
    reading: str | None
    controller: str
    dt: float = Field(description="control step, s")
    created: float = Field(description="Unix s")
    t: float | None = Field(description="simulation time reached, s")
    step: int | None
    state: str = Field(description="running, paused or diverged")
    speed: float | None
    rtf: float | None
    lag: float | None = Field(description="s")
    jitter: float | None = Field(description="s")
    resyncs: int | None
    saturated: bool | None
    reason: str | None
    diverged_t: float | None = Field(description="s")
    fallen: bool | None
    fallen_t: float | None = Field(description="s")
    clients: int | None
    metrics: dict[str, Number | None]
    config: ConfigMap = Field(description="the configuration in force")
    pending: ConfigMap = Field(description="keys that apply at the next reset")
    variant: int | None = Field(description="the preset's variant, 0-based")
    preset_config: ConfigMap | None = Field(description="the configuration a reset to the preset runs")
    gains: GainsOrigin


class ImportedSessionInfo(SessionInfo):
    """``POST .../import``: the session, and what was imported."""

    imported: dict[str, Any] = Field(description='{"kind": "replay"|"preset", ...}')


class ParamsAnswer(BaseModel):
    """``PATCH .../params``: what applies now and what waits for the next reset."""

    applied: ConfigMap
    pending: ConfigMap
    step: int = Field(description="the control step the changes apply from")
    t: float = Field(description="s")


class PushAnswer(BaseModel):
    """``POST .../disturbance``: the push's step, time and keys."""

    step: int
    t: float = Field(description="s")
    changes: ConfigMap = Field(description="push.t (s), push.force (N), push.duration (s), push.height (m)")


class ReplayDocument(BaseModel):
    """A run's replay document: ``iwip-lab simulate --replay`` repeats it byte for byte."""

    version: int
    preset: str | None
    reading: str | None
    config: ConfigMap = Field(description="the configuration at the run's start")
    events: list[Event]
    steps: int = Field(description="control steps of the run")
    duration: float = Field(description="s")


class Rows(BaseModel):
    """``.../rows?format=json``: logged rows, every ``stride``-th step, NaN as null."""

    first_step: int | None
    stride: int | None
    dt: float = Field(description="s")
    columns: list[str]
    available_from: float | None = Field(description="s: where the stored rows start")
    n_rows: int
    rows: list[list[float | None]]


class ShareAnswer(BaseModel):
    """``POST .../share``: the session's share key and the link carrying it in its fragment."""

    session: str
    key: str
    link: str


class View(BaseModel):
    """The logged state at the viewed control step (SI units)."""

    t: float = Field(description="s")
    step: int
    theta1: float = Field(description="rad")
    theta2: float = Field(description="rad")
    theta2_dot: float = Field(description="rad/s")
    tau: float = Field(description="N m")
    push_force: float = Field(description="N")


class ViewAnswer(BaseModel):
    """``GET``/``PUT .../view``: what the 3D view shows (null: the present)."""

    live: bool
    view: View | None
    t_now: float = Field(description="s")
    step_now: int


class ForkAnswer(BaseModel):
    """``POST .../fork``: where the run resumed, the archived run it replaced and the session."""

    forked: bool
    step: int
    t: float = Field(description="s")
    archived: str | None = Field(description="the replaced run's id in the run library")
    session: SessionInfo


class RunInfo(BaseModel):
    """A stored run of the run library (``config`` only where one run is answered)."""

    id: str
    name: str | None
    tags: list[str]
    session: str | None
    shared: bool = Field(
        description="no owner: a run of the shared default session (or made in-process), listed to every browser"
    )
    state: str = Field(description="recording or stored")
    reason: str | None
    preset: str | None
    reading: str | None
    controller: str | None
    dt: float = Field(description="s")
    first_step: int
    steps: int
    lost_rows: int
    lost_ranges: list[list[int]] = Field(
        default_factory=list,
        description="[first, stop) step pairs of the rows lost (the disk refused them past the writer's budget)",
    )
    bytes: int = Field(description="compressed")
    events: int = Field(description="count")
    created: float = Field(description="Unix s")
    updated: float | None = Field(description="Unix s")
    finished: float | None = Field(description="Unix s")
    system: str = Field(
        description="its system.name: its metrics in that system's units (GET /api/systems' metric_units)"
    )
    metrics: dict[str, Number | None] | None
    t_start: float = Field(description="s")
    duration: float = Field(description="s")
    config: ConfigMap | None = None


class RunDetail(RunInfo):
    """``GET /api/runs/{run}``: the RunInfo, its configuration at the start and its events."""

    event_list: list[Event]
