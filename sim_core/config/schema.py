"""Parameter specifications: the single source of truth for every configuration key.

Every key of a run's configuration (``plant.I``, ``controller.astw.mu``, ...) has one
:class:`ParamSpec`: its type, default, bounds, unit, the paper's symbol, a description and,
for controller gains, the steps of the paper's 8-step tuning algorithm it belongs to. The
CLI, the presets loader and the server all validate through :func:`coerce`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

Kind = Literal["float", "int", "bool", "choice"]


class ConfigError(ValueError):
    """A configuration value was rejected; ``key`` names the offending field."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


@dataclass(frozen=True)
class ParamSpec:
    """One configuration key.

    ``minimum``/``maximum`` are inclusive bounds for numbers; ``nullable`` numbers accept
    ``None`` (meaning "derive it", e.g. ``plant.I`` from the physical parameters, or a
    controller's ``Theta`` from the model). ``tuning_steps`` are the steps (1-8) of the
    paper's tuning algorithm in which the key is set or adjusted.
    """

    key: str
    kind: Kind
    default: Any
    description: str
    unit: str = ""
    symbol: str = ""
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    nullable: bool = False
    log_scale: bool = False
    tuning_steps: tuple[int, ...] = ()
    live: bool = True  # may change while a run goes on

    def to_json(self) -> dict[str, Any]:
        """Return a JSON-ready description (infinite bounds become ``None``)."""
        d = asdict(self)
        for name in ("default", "minimum", "maximum"):
            v = d[name]
            if isinstance(v, float) and not math.isfinite(v):
                d[name] = None if name != "default" else ("inf" if v > 0 else "-inf")
        d["choices"] = list(self.choices)
        d["tuning_steps"] = list(self.tuning_steps)
        return d


def fspec(
    key: str,
    default: float | None,
    description: str,
    unit: str = "",
    symbol: str = "",
    minimum: float | None = None,
    maximum: float | None = None,
    **kw: Any,
) -> ParamSpec:
    """Shorthand for a float :class:`ParamSpec`."""
    return ParamSpec(
        key=key,
        kind="float",
        default=None if default is None else float(default),
        description=description,
        unit=unit,
        symbol=symbol,
        minimum=minimum,
        maximum=maximum,
        **kw,
    )


def coerce(spec: ParamSpec, value: Any) -> Any:
    """Validate ``value`` for ``spec`` and return it in canonical form.

    Strings are parsed (so CLI ``--set`` values work); ``"null"``/``"none"`` give None for
    nullable keys; ``"inf"`` is accepted where the bounds allow it. Raises
    :class:`ConfigError` naming the key.
    """
    key = spec.key
    if isinstance(value, str):
        text = value.strip()
        if spec.nullable and text.lower() in ("null", "none", ""):
            return None
        if spec.kind == "choice":
            value = text
        elif spec.kind == "bool":
            low = text.lower()  # only the words JSON and TOML write (0/1 are refused, as by the API)
            if low == "true":
                value = True
            elif low == "false":
                value = False
            else:
                raise ConfigError(key, f"expected true or false, got {value!r}")
        else:
            try:
                value = float(text) if spec.kind == "float" else int(text)
            except ValueError:
                raise ConfigError(key, f"expected a number, got {value!r}") from None
    if value is None:
        if spec.nullable:
            return None
        raise ConfigError(key, "may not be null")
    if spec.kind == "choice":
        if not isinstance(value, str) or value not in spec.choices:
            raise ConfigError(key, f"expected one of {list(spec.choices)}, got {value!r}")
        return value
    if spec.kind == "bool":
        if isinstance(value, bool):
            return value
        raise ConfigError(key, f"expected true or false, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(key, f"expected a number, got {type(value).__name__} {value!r}")
    if spec.kind == "int":
        if isinstance(value, float):
            if not value.is_integer():
                raise ConfigError(key, f"expected a whole number, got {value!r}")
            value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:
            digits = len(str(abs(value)))
            raise ConfigError(
                key, f"an integer of {digits} digits is beyond the largest float (about 1.8e308)"
            ) from None
    if isinstance(value, float) and math.isnan(value):
        raise ConfigError(key, "NaN is not a valid value")
    if spec.minimum is not None and value < spec.minimum:
        raise ConfigError(key, f"{value!r} is below the minimum {spec.minimum!r}")
    if spec.maximum is not None and value > spec.maximum:
        raise ConfigError(key, f"{value!r} is above the maximum {spec.maximum!r}")
    return value


@dataclass
class Registry:
    """An ordered set of :class:`ParamSpec` keyed by their dotted key."""

    specs: dict[str, ParamSpec] = field(default_factory=dict)

    def add(self, *specs: ParamSpec) -> None:
        """Register specs; a duplicate key is a programming error."""
        for s in specs:
            if s.key in self.specs:
                raise RuntimeError(f"duplicate parameter key {s.key}")
            self.specs[s.key] = s

    def __getitem__(self, key: str) -> ParamSpec:
        return self.specs[key]

    def __contains__(self, key: object) -> bool:
        return key in self.specs

    def defaults(self) -> dict[str, Any]:
        """Return ``{key: default}`` for every key."""
        return {k: s.default for k, s in self.specs.items()}

    def spec(self, key: str) -> ParamSpec:
        """Return the spec of ``key`` or raise :class:`ConfigError` for an unknown key."""
        try:
            return self.specs[key]
        except KeyError:
            close = [k for k in self.specs if k.split(".")[-1] == key.split(".")[-1]]
            hint = f" (did you mean {', '.join(close[:4])}?)" if close else ""
            raise ConfigError(key, f"unknown configuration key{hint}") from None
