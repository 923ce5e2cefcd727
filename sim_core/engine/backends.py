"""Controller backends other than the kernel's own laws: the engine's injection point.

``controller.backend = "kernel"`` (the default) steps the compiled kernel alone. Any other
backend is a :class:`ControllerBackend` that a higher layer registers under its name with
:func:`register` (``sim_core.codegen.sil`` registers ``"c"``, the exported C module in the
loop), so the engine never imports what builds it. :data:`PROVIDERS` names the module that
registers each known backend: it is loaded by name the first time the backend is asked for
(a plug-in table, as entry points are), so ``controller.backend = "c"`` works without anyone
importing the C export first.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from sim_core.config.schema import ConfigError

KERNEL = "kernel"  # the compiled kernel's own law: no backend object


class ControllerBackend(Protocol):
    """What :class:`~sim_core.engine.simulation.Simulation` asks of a backend."""

    def load_params(self, p: np.ndarray) -> None:
        """Take the packed parameters ``p`` (``sim_core.config.values.pack``) as the new gains."""

    def run_steps(
        self, p: np.ndarray, x: np.ndarray, c: np.ndarray, s: np.ndarray, rng: np.ndarray, k0: int, n: int, log: Any
    ) -> tuple[int, int]:
        """:func:`sim_core.engine.kernel.run_steps`'s contract: (steps done, status)."""
        ...


@dataclass(frozen=True)
class BackendKind:
    """A registered backend: ``check`` raises :class:`ConfigError` on ``controller.backend`` if
    it cannot run a configuration; ``make`` builds it for a configuration and its packed
    parameters."""

    check: Callable[[Mapping[str, Any]], None]
    make: Callable[[Mapping[str, Any], np.ndarray], ControllerBackend]


_KINDS: dict[str, BackendKind] = {}
PROVIDERS = {"c": "sim_core.codegen.sil"}
"""The module that registers each known backend, loaded on first use."""


def register(name: str, check: Callable[[Mapping[str, Any]], None], make: Callable[..., ControllerBackend]) -> None:
    """Make ``controller.backend = name`` run with backends built by ``make``."""
    _KINDS[name] = BackendKind(check, make)


def _kind(name: str) -> BackendKind:
    if name not in _KINDS and name in PROVIDERS:
        importlib.import_module(PROVIDERS[name])  # (it calls register)
    kind = _KINDS.get(name)
    if kind is None:
        raise ConfigError("controller.backend", f"no backend {name!r} is registered (known: {sorted(_KINDS)})")
    return kind


def check(cfg: Mapping[str, Any]) -> None:
    """Raise :class:`ConfigError` on ``controller.backend`` if that backend cannot run ``cfg``."""
    if cfg["controller.backend"] != KERNEL:
        _kind(cfg["controller.backend"]).check(cfg)


def make(cfg: Mapping[str, Any], p: np.ndarray) -> ControllerBackend | None:
    """The backend ``cfg`` names, built on its packed parameters ``p``; None for the kernel."""
    if cfg["controller.backend"] == KERNEL:
        return None
    return _kind(cfg["controller.backend"]).make(cfg, p)
