"""Validation of every external input: pydantic models built from the simulation core's schema.

The request models for configuration keys are generated from :data:`sim_core.REGISTRY`
(the controllers' and the plant's :class:`~sim_core.ParamSpec`), one optional field per
dotted key, so the OpenAPI page documents every key with its type and bounds. Each field
delegates its check to :func:`sim_core.config.schema.coerce` (the one validator the CLI and the
presets use), after refusing strings where JSON numbers or booleans belong. Errors come back
in FastAPI's 422 shape with the offending key in ``loc``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, Literal

from fastapi.exceptions import RequestValidationError
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    create_model,
    field_validator,
)
from pydantic_core import PydanticCustomError

from server.realtime.pacing import MAX_SPEED, MIN_SPEED
from sim_core import CONTROLLERS, REGISTRY, ConfigError, ParamSpec
from sim_core.config.presets import list_presets
from sim_core.config.readings import reading_names
from sim_core.config.schema import coerce

SESSION_ID = re.compile(r"^[A-Za-z0-9_-]{1,40}$")
MAX_STEPS_PER_REQUEST = 1_000_000
DETAILED_ERRORS = 1_000  # >= the most errors an answer lists (Settings.max_errors <= 1000)
_INF_WORDS = {"inf": math.inf, "+inf": math.inf, "infinity": math.inf, "-inf": -math.inf, "-infinity": -math.inf}


def api_coerce(spec: ParamSpec, value: Any) -> Any:
    """Validate a JSON value for ``spec``: like :func:`coerce`, but booleans are strict (0/1
    refused), numbers finite, and a string is accepted only for a choice, or as
    ``"inf"``/``"-inf"`` for a float (JSON cannot write infinity)."""
    if spec.kind == "bool" and not isinstance(value, bool | str | None):
        raise ConfigError(spec.key, f"expected a JSON boolean (true or false), got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(spec.key, 'expected a finite JSON number (write "inf" or "-inf" as a string)')
    if isinstance(value, str) and spec.kind != "choice":
        word = value.strip().lower()
        if spec.kind == "float" and word in _INF_WORDS:
            value = _INF_WORDS[word]
        else:
            raise ConfigError(
                spec.key, f"expected a JSON {'boolean' if spec.kind == 'bool' else 'number'}, got the string {value!r}"
            )
    return coerce(spec, value)


def _check(spec: ParamSpec) -> Callable[[Any], Any]:
    def check(value: Any) -> Any:
        try:
            return api_coerce(spec, value)
        except ConfigError as exc:
            raise PydanticCustomError("value_error", "{message}", {"message": exc.message}) from None

    return check


def _annotation(spec: ParamSpec) -> Any:
    base: Any
    if spec.kind == "float":
        base = float
    elif spec.kind == "int":
        base = int
    elif spec.kind == "bool":
        base = bool
    else:
        base = Literal[spec.choices]
    if spec.nullable:
        base = base | None
    return Annotated[base, BeforeValidator(_check(spec))]


def _field(spec: ParamSpec) -> Any:
    extra: dict[str, Any] = {}
    if spec.kind in ("float", "int"):
        if spec.minimum is not None and math.isfinite(spec.minimum):
            extra["minimum"] = spec.minimum
        if spec.maximum is not None and math.isfinite(spec.maximum):
            extra["maximum"] = spec.maximum
    unit = f" [{spec.unit}]" if spec.unit else ""
    live = "" if spec.live else " (applies at the next reset)"
    return Field(
        default=None, alias=spec.key, description=f"{spec.description}{unit}{live}", json_schema_extra=extra or None
    )


CROSS_KEY_RULES = (
    "Beyond each key's own bounds the server refuses (422 naming the key) what JSON Schema cannot "
    "state: plant.wheel_r_inner must be smaller than plant.wheel_r_outer; "
    "disturbance.d_t1 must not be before disturbance.d_t0; LQR weights whose Riccati equation has "
    "no stabilising solution; a plant whose pendulum inertia about the pivot (m l^2 + M L1^2 + i1) "
    "or wheel inertia i2 is not positive."
)
"""The configuration's rules between keys, written into every configuration map's description
(``bench/fuzz.py``'s ``BEYOND_SCHEMA`` checks that the schema says them)."""
STRICT_INTEGER = "a JSON integer: 16.0 is refused (JSON Schema's integer takes it)"
"""The description of a strict model's integer fields."""


def _params_model() -> type[BaseModel]:
    fields: dict[str, Any] = {}
    for spec in REGISTRY.specs.values():
        fields[spec.key.replace(".", "__")] = (_annotation(spec), _field(spec))
    model: type[BaseModel] = create_model(
        "ParamsPatch",
        __config__=ConfigDict(extra="forbid", populate_by_name=False),
        __doc__=f"Dotted configuration keys and their new values (any subset; at least one). {CROSS_KEY_RULES}",
        **fields,
    )
    return model


ParamsPatch = _params_model()
"""Request model of ``PATCH /api/sessions/{id}/params``: every configuration key optional."""


def params_schema(schema: dict[str, Any]) -> None:
    """``json_schema_extra`` of an optional map of configuration keys: the keys and values
    :data:`ParamsPatch` takes (cross-key rules, e.g. ``plant.wheel_r_inner < plant.wheel_r_outer``,
    stay the server's: a 422 naming the key)."""
    mapping = config_map_schema()
    mapping["minProperties"] = 1  # (an empty map is refused: expected at least one configuration key)
    schema.pop("additionalProperties", None)
    schema["anyOf"] = [mapping, {"type": "null"}]


def config_map_schema() -> dict[str, Any]:
    """The JSON Schema of a map of configuration keys (:data:`ParamsPatch`'s keys and values),
    its description stating the rules between keys (:data:`CROSS_KEY_RULES`)."""
    patch = ParamsPatch.model_json_schema()
    mapping: dict[str, Any] = {k: patch[k] for k in ("type", "properties", "additionalProperties") if k in patch}
    mapping["description"] = CROSS_KEY_RULES
    for key in _INFINITE_KEYS:  # "inf", as the configuration's export writes an infinite value
        number = mapping["properties"][key]
        mapping["properties"][key] = {"anyOf": [number, {"const": "inf"}], "description": number.get("description")}
    return mapping


def _takes_infinity(spec: ParamSpec) -> bool:
    try:
        coerce(spec, "inf")
    except ConfigError:
        return False
    return True


_INFINITE_KEYS = tuple(key for key, spec in REGISTRY.specs.items() if spec.kind == "float" and _takes_infinity(spec))


def string_schema(**constraints: Any) -> Callable[[dict[str, Any]], None]:
    """``json_schema_extra`` adding ``constraints`` (pattern, maxLength...) to the string of an
    optional string field, in the document only (the field's validator says what is wrong)."""

    def extra(schema: dict[str, Any]) -> None:
        for option in schema.get("anyOf", [schema]):
            if option.get("type") == "string":
                option.update(constraints)

    return extra


def names_schema(names: Callable[[], Sequence[str]]) -> Callable[[dict[str, Any]], None]:
    """``json_schema_extra`` listing ``names()`` (when the document is built) as the enum of an
    optional string field, or of a list of strings' items."""

    def extra(schema: dict[str, Any]) -> None:
        for option in schema.get("anyOf", [schema]):
            target = option.get("items", option)
            if target.get("type") == "string":
                target["enum"] = list(names())

    return extra


def exactly_one_schema(*fields: str) -> Callable[[dict[str, Any]], None]:
    """A model's ``json_schema_extra``: exactly one of ``fields`` given and not null (the rule of
    its ``model_validator``, so that the document says it too)."""

    def extra(schema: dict[str, Any]) -> None:
        schema["oneOf"] = [{"required": [f], "properties": {f: {"not": {"type": "null"}}}} for f in fields]

    return extra


def _clean_error(err: Mapping[str, Any], prefix: Sequence[str | int], config_keys: bool) -> dict[str, Any]:
    """``loc``, ``msg`` and ``type`` only (the input may be NaN, which JSON cannot carry)."""
    loc = [*prefix, *err.get("loc", ())]
    msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
    kind = str(err.get("type", "value_error"))
    if config_keys and kind == "extra_forbidden" and err.get("loc"):
        try:
            REGISTRY.spec(str(err["loc"][-1]))
        except ConfigError as exc:
            msg = exc.message  # "unknown configuration key (did you mean ...?)"
    return {"loc": loc, "msg": msg, "type": kind}


def validation_error(
    errors: Sequence[Mapping[str, Any]], prefix: Sequence[str | int] = ("body",), config_keys: bool = False
) -> RequestValidationError:
    """A 422 error (FastAPI's shape) from pydantic-style ``errors``, their ``loc`` under ``prefix``
    (only the first ``DETAILED_ERRORS`` get a "did you mean" hint: answers list fewer anyway)."""
    return RequestValidationError(
        [_clean_error(e, prefix, config_keys and i < DETAILED_ERRORS) for i, e in enumerate(errors)]
    )


def config_error(exc: ConfigError, prefix: Sequence[str | int] = ("body",)) -> RequestValidationError:
    """A 422 error naming the key of a :class:`ConfigError`."""
    return RequestValidationError([{"loc": [*prefix, exc.key], "msg": exc.message, "type": "value_error"}])


def parse_params(body: Any, prefix: Sequence[str | int] = ("body",)) -> dict[str, Any]:
    """Validate a mapping of dotted keys; returns the canonical values. Raises a 422 error."""
    if not isinstance(body, dict):
        raise validation_error(
            [{"loc": (), "msg": "expected a JSON object of configuration keys", "type": "dict_type"}], prefix
        )
    if not body:
        raise validation_error(
            [{"loc": (), "msg": "expected at least one configuration key", "type": "value_error"}], prefix
        )
    try:
        model = ParamsPatch.model_validate(body)
    except ValidationError as exc:
        raise validation_error(exc.errors(), prefix, config_keys=True) from None
    clean = model.model_dump(by_alias=True, exclude_unset=True)
    return {key: clean[key] for key in body}


def _preset_name(value: str | None) -> str | None:
    if value is not None and value not in list_presets():
        raise ValueError(f"unknown preset {value!r} (GET /api/presets lists them)")
    return value


def _reading_name(value: str | None) -> str | None:
    if value is not None and value not in reading_names():
        raise ValueError(f"unknown reading {value!r} (GET /api/readings lists them)")
    return value


def _controller_name(value: str | None) -> str | None:
    if value is not None and value not in CONTROLLERS:
        raise ValueError(f"unknown controller {value!r}; expected one of {list(CONTROLLERS)}")
    return value


PresetName = Annotated[str | None, AfterValidator(_preset_name), Field(json_schema_extra=names_schema(list_presets))]
"""A preset's name, or None; an unknown one is a validation error naming the field (the OpenAPI
document lists the presets there were when it was built)."""
ReadingName = Annotated[str | None, AfterValidator(_reading_name), Field(json_schema_extra=names_schema(reading_names))]
"""A reading's name, or None; an unknown one is a validation error naming the field."""
ControllerName = Annotated[
    str | None, AfterValidator(_controller_name), Field(json_schema_extra=names_schema(lambda: list(CONTROLLERS)))
]
"""A controller's name, or None; an unknown one is a validation error naming the field."""
SESSION_ID_SCHEMA = string_schema(pattern=SESSION_ID.pattern, maxLength=40)
"""The document's form of a session id (:data:`SESSION_ID`)."""

Speed = Annotated[
    float,
    Field(ge=MIN_SPEED, le=MAX_SPEED, allow_inf_nan=False, description="speed factor (simulated s per wall-clock s)"),
]


def _steps_with_step_only(schema: dict[str, Any]) -> None:
    schema["if"] = {"properties": {"action": {"not": {"const": "step"}}}}
    schema["then"] = {"properties": {"steps": {"type": "null"}}}


class ControlRequest(BaseModel):
    """``POST /api/sessions/{id}/control``: run control, speed, preset and controller changes."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra=_steps_with_step_only)

    action: Literal["start", "pause", "reset", "step"]
    speed: Speed | None = None
    preset: PresetName = Field(default=None, description="load this preset (restarts the log)")
    reading: ReadingName = Field(
        default=None, description="reload the preset under this reading (restarts the log; default: keep the session's)"
    )
    controller: ControllerName = Field(
        default=None,
        description="switch to this controller (restarts the log; its gains for the scenario are loaded)",
    )
    variant: int | None = Field(
        default=None,
        ge=0,
        le=1000,
        description="run this variant of the preset (0-based index into GET /api/presets' variants; restarts the "
        f"log); one beyond the preset's variants (0-based): 422; {STRICT_INTEGER}",
    )
    steps: int | None = Field(
        None,
        ge=1,
        le=MAX_STEPS_PER_REQUEST,
        description=f"control steps for action 'step' (default 1); {STRICT_INTEGER}",
    )

    @field_validator("steps")
    @classmethod
    def _steps_only_with_step(cls, v: int | None, info: ValidationInfo) -> int | None:
        if v is not None and info.data.get("action") != "step":
            raise ValueError("steps is only accepted with action 'step'")
        return v


def _push_check(key: str) -> Callable[[Any], Any]:
    check = _check(REGISTRY[key])
    return lambda v: None if v is None else check(v)


def _push_field(key: str, description: str) -> Any:
    """The optional field of ``key`` (push.*): its bounds in the document, as for the params."""
    spec = REGISTRY[key]

    def extra(schema: dict[str, Any]) -> None:
        for option in schema.get("anyOf", [schema]):
            if option.get("type") == "number":
                option.update(minimum=spec.minimum, maximum=spec.maximum)

    return Field(default=None, description=description, json_schema_extra=extra)


class DisturbanceRequest(BaseModel):
    """``POST /api/sessions/{id}/disturbance``: trigger the punctual push now."""

    model_config = ConfigDict(extra="forbid")

    force: Annotated[float | None, BeforeValidator(_push_check("push.force"))] = _push_field(
        "push.force", "peak force, N (push.force)"
    )
    duration: Annotated[float | None, BeforeValidator(_push_check("push.duration"))] = _push_field(
        "push.duration", "contact duration, s (push.duration)"
    )
    height: Annotated[float | None, BeforeValidator(_push_check("push.height"))] = _push_field(
        "push.height", "impact height above the pivot, m (push.height)"
    )


class CreateSessionRequest(BaseModel):
    """``POST /api/sessions``: a new session (paused at t = 0 unless ``start``)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    id: str | None = Field(
        default=None,
        description="session id (letters, digits, '-', '_'; generated if absent)",
        json_schema_extra=SESSION_ID_SCHEMA,
    )
    preset: PresetName = Field(default=None, description="preset name (default: the server's default preset)")
    reading: ReadingName = Field(
        default=None, description="reading of the paper (GET /api/readings; default: the default reading)"
    )
    controller: ControllerName = Field(default=None, description="controller name (overrides the preset's)")
    params: dict[str, Any] | None = Field(
        default=None, description="configuration overrides, dotted keys", json_schema_extra=params_schema
    )
    start: bool = Field(default=False, description="start running at once")
    speed: Speed = 1.0

    @field_validator("id")
    @classmethod
    def _id(cls, v: str | None) -> str | None:
        if v is not None and not SESSION_ID.match(v):
            raise ValueError("expected 1-40 letters, digits, '-' or '_'")
        return v
