"""The Class-I systems the lab knows, one module each (``iwip``, ``tora``, ``acrobot``), by name.

A system module gives one class implementing :class:`sim_core.systems.base.ClassISystem`;
adding a system is adding its module here. Nothing is imported until asked for.
"""

from __future__ import annotations

import importlib

from sim_core.systems.base import ClassISystem

SYSTEM_NAMES = ("iwip", "tora", "acrobot")
_CLASSES = {"iwip": "IWIP", "tora": "Tora", "acrobot": "Acrobot"}


class UnknownSystemError(KeyError):
    """A system name the lab does not know."""


def system_class(name: str) -> type[ClassISystem]:
    """The class of system ``name`` (one of :data:`SYSTEM_NAMES`)."""
    if name not in _CLASSES:
        raise UnknownSystemError(f"system: unknown {name!r} (known: {', '.join(SYSTEM_NAMES)})")
    cls: type[ClassISystem] = getattr(importlib.import_module(f"sim_core.systems.{name}"), _CLASSES[name])
    return cls


def get_system(name: str) -> ClassISystem:
    """System ``name`` with its default parameters and design."""
    return system_class(name)()
