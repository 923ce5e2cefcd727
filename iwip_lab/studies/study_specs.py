"""A study's runs made when read: until it runs, a run of a large study holds its point, not its configuration."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, overload

import numpy as np

from iwip_lab.cli.checks import check_run
from sim_core.config.scenario import Scenario
from sim_core.config.schema import ConfigError
from sim_core.config.values import check_consistency, resolve, validate


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: ``config`` are overrides on the defaults (preset, variant, values)."""

    index: int
    label: str
    config: dict[str, Any]
    values: dict[str, Any] = field(default_factory=dict)
    preset: str | None = None
    group: str = ""
    keep_log: bool = False
    reading: str | None = None


class MonteCarloPoints(Sequence[dict[str, Any]]):
    """``n`` points drawn uniformly in ``ranges`` (key, lo, hi) by NumPy's PCG64 seeded with ``seed``;
    each point's dict is made when read (8 bytes a value held)."""

    def __init__(self, n: int, ranges: Sequence[tuple[str, float, float]], seed: int) -> None:
        self._draws = np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, len(ranges)))
        self._ranges = list(ranges)

    def __len__(self) -> int:
        return int(self._draws.shape[0])

    @overload
    def __getitem__(self, i: int) -> dict[str, Any]: ...
    @overload
    def __getitem__(self, i: slice) -> list[dict[str, Any]]: ...
    def __getitem__(self, i: int | slice) -> dict[str, Any] | list[dict[str, Any]]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        row = self._draws[i]
        return {key: validate(key, float(lo + (hi - lo) * row[j])) for j, (key, lo, hi) in enumerate(self._ranges)}


class Study(Sequence[RunSpec]):
    """One :class:`RunSpec` per (point, controller), point-major, each made when read.

    Run ``i``'s configuration is the scenario (``preset``, its controller, ``reading``) with ``fixed``
    and then the point on top, resolved as :func:`~sim_core.config.values.resolve` of all three would
    (the scenario and ``fixed`` resolved once per controller, the point's keys validated on top).
    """

    def __init__(
        self,
        preset: str,
        points: Sequence[Mapping[str, Any]],
        controllers: Sequence[str | None],
        fixed: Mapping[str, Any],
        keep_log: bool,
        reading: str,
    ) -> None:
        self.preset, self.points, self.controllers = preset, points, list(controllers)
        self.fixed, self.keep_log, self.reading = dict(fixed), keep_log, reading
        self._bases: dict[str | None, tuple[dict[str, Any], dict[str, Any]]] = {}  # (overrides, resolved)

    def __len__(self) -> int:
        return max(1, len(self.points)) * len(self.controllers)

    def _point(self, i: int) -> Mapping[str, Any]:
        return self.points[i // len(self.controllers)] if len(self.points) else {}

    def resolved(self, i: int) -> tuple[dict[str, Any], dict[str, Any]]:
        """(overrides, resolved configuration) of run ``i``; raises ConfigError naming the key."""
        point = self._point(i)
        if "controller.name" in point and self.controllers != [None]:
            raise ConfigError("controller.name", "vary it with --controller or --grid, not both")
        ctrl = self.controllers[i % len(self.controllers)]
        controller = ctrl if ctrl is not None else point.get("controller.name")
        if controller not in self._bases:
            overrides = {**Scenario(self.preset, controller, self.reading).overrides(), **self.fixed}
            self._bases[controller] = (overrides, resolve(overrides))
        overrides, base = self._bases[controller]
        cfg = dict(base)
        for key, value in point.items():
            cfg[key] = validate(key, value)
        check_consistency(cfg)
        return {**overrides, **point}, cfg

    def check(self) -> None:
        """Every run's configuration validated, and its log within the budget (nothing kept)."""
        for i in range(len(self)):
            _, cfg = self.resolved(i)
            check_run(float(cfg["sim.duration"]), float(cfg["sim.dt"]))

    @overload
    def __getitem__(self, i: int) -> RunSpec: ...
    @overload
    def __getitem__(self, i: slice) -> list[RunSpec]: ...
    def __getitem__(self, i: int | slice) -> RunSpec | list[RunSpec]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        i %= len(self)
        config, cfg = self.resolved(i)
        point = self._point(i)
        desc = ", ".join(f"{k}={_fmt(v)}" for k, v in point.items())
        label = f"{self.preset} {cfg['controller.name']}" + (f" [{desc}]" if desc else "")
        return RunSpec(i, label, config, dict(point), self.preset, keep_log=self.keep_log, reading=self.reading)

    def __iter__(self) -> Iterator[RunSpec]:
        return (self[i] for i in range(len(self)))


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


class ChunkResolver:
    """``resolve(spec.config)`` of a task's specs, the part of each configuration outside the spec's
    ``values`` resolved once for all the specs that share it, its ``values`` validated on top.

    The same dict as :func:`~sim_core.config.values.resolve` of the whole (the defaults, each key
    validated on its own onto them, then the cross-field checks), without validating a study's 30
    fixed keys again for each of its runs (0.4 of a worker's Python time per run)."""

    def __init__(self) -> None:
        self._bases: dict[tuple[tuple[str, type, Any], ...], dict[str, Any]] = {}

    def __call__(self, spec: RunSpec) -> dict[str, Any]:
        varied = spec.values
        fixed = tuple((k, type(v), v) for k, v in spec.config.items() if k not in varied)
        try:
            base = self._bases.get(fixed)
        except TypeError:  # a value that is not hashable: resolved whole
            return resolve(spec.config)
        if base is None:
            base = self._bases[fixed] = resolve({k: v for k, _, v in fixed})
        cfg = dict(base)
        for key, value in spec.config.items():
            if key in varied:
                cfg[key] = validate(key, value)
        check_consistency(cfg)
        return cfg
