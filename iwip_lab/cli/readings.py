"""``iwip-lab readings`` and the ``--reading`` / ``--readings`` options of the other commands."""

from __future__ import annotations

import argparse
import json
import textwrap

from sim_core.config.readings import BASELINE_READING, DEFAULT_READING, ReadingError, load_reading, reading_names


def add_reading_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--reading NAME`` (validated when the command runs; default: the default reading)."""
    parser.add_argument(
        "--reading",
        default=None,
        metavar="NAME",
        help=f"reading of the paper whose overrides go between the preset's and --set (default {DEFAULT_READING};"
        " see `iwip-lab readings`)",
    )


def checked_reading(name: str | None) -> str:
    """The reading ``name`` (None: the default), loaded once to validate it."""
    return load_reading(DEFAULT_READING if name is None else name).name


def parse_readings(text: str) -> list[str]:
    """``all`` or comma-separated reading names -> the list, each validated; raises ReadingError."""
    if text.strip() == "all":  # the presets as they are first, then by name
        names = reading_names()
        return sorted(names, key=lambda n: (n != BASELINE_READING, n))
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ReadingError("--readings", "expected 'all' or comma-separated reading names")
    for n in names:
        try:
            load_reading(n)
        except ReadingError as exc:
            raise ReadingError("--readings", exc.message) from None
    return list(dict.fromkeys(names))


def cmd_readings(args: argparse.Namespace) -> int:
    """List the readings: name, title, rationale, what each sets on which presets."""
    items = [load_reading(n).summary() for n in reading_names()]
    if args.json:
        print(json.dumps(items, indent=2))
        return 0
    for it in items:
        mark = " (default)" if it["default"] else ""
        print(f"{it['name']}{mark}: {it['title']}")
        print(textwrap.indent(textwrap.fill(it["rationale"], 96), "    "))
        for rule in it["rules"]:
            where = ", ".join(rule["presets"]) + (f" (not {', '.join(rule['exclude'])})" if rule["exclude"] else "")
            sets = ", ".join(f"{k} = {v}" for k, v in rule["set"].items())
            print(f"    on {where}: {sets}")
        if not it["rules"]:
            print("    no overrides: the presets as they are")
    return 0
