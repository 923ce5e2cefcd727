"""``iwip-lab systems``: the Class-I systems the lab knows, one per line, name first."""

from __future__ import annotations

import argparse
import json
from typing import Any

from sim_core.systems import SYSTEM_NAMES, system_class
from sim_core.systems.base import describe


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``systems`` on the CLI's subparsers."""
    sp = sub.add_parser("systems", help="list the Class-I systems (iwip, tora, acrobot)")
    sp.add_argument("--json", action="store_true", help="coordinates and parameters with units and sources")
    sp.set_defaults(func=cmd_systems)
    return sp


def system_record(name: str) -> dict[str, Any]:
    """One system as JSON: name, description, coordinates (q1 unactuated, q2 actuated), parameters."""
    cls = system_class(name)
    return {
        "name": name,
        "description": cls.description,
        "triangular_normal_form": cls.triangular,
        "coordinates": [{"name": c.name, "unit": c.unit, "meaning": c.meaning} for c in cls.coordinates],
        "parameters": [vars(p) for p in describe(cls().params)],
    }


def cmd_systems(args: argparse.Namespace) -> int:
    """Print the systems: ``name  description`` per line, or JSON with ``--json``."""
    if args.json:
        print(json.dumps([system_record(name) for name in SYSTEM_NAMES], indent=2))
        return 0
    width = max(len(name) for name in SYSTEM_NAMES)
    for name in SYSTEM_NAMES:
        print(f"{name:<{width}}  {system_class(name).description}")
    return 0
