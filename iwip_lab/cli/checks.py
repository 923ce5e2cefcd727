"""Up-front checks of the command line's inputs: one-line argparse errors, files read and written, the log budget."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

from sim_core.config.presets import load_preset
from sim_core.config.schema import ConfigError
from sim_core.engine import budget as B

CLI_LOG_BUDGET = 4 * 2**30
"""Default bytes a headless run's log may take (``IWIP_CLI_LOG_BUDGET``, e.g. ``16GiB``)."""
MAX_INPUT_BYTES = 64 * 2**20
"""Largest JSON document ``--config`` / ``--replay`` reads, B."""


class CliError(Exception):
    """A user error: printed as ``error: ...`` with exit status 2."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (``iwip-lab simulate: error: ...``), exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` as one line and exit with status 2."""
        text = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {text} (see --help)\n")


def writable(path: str, option: str) -> Path:
    """``path`` as a file this process can create or replace; raises CliError naming ``option``."""
    p = Path(path)
    if not path.strip():
        raise CliError(f"{option}: empty path")
    if p.is_dir():
        raise CliError(f"{option} {path}: is a directory")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise CliError(f"{option} {path}: folder {parent} does not exist")
    if (p.exists() and not os.access(p, os.W_OK)) or not os.access(parent, os.W_OK | os.X_OK):
        raise CliError(f"{option} {path}: not writable")
    return p


def writable_dir(path: str, option: str) -> Path:
    """``path`` as a folder this process can create or write into; raises CliError naming ``option``."""
    p = Path(path)
    if not path.strip():
        raise CliError(f"{option}: empty path")
    if p.exists() and not p.is_dir():
        raise CliError(f"{option} {path}: exists and is not a folder")
    existing = p
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise CliError(f"{option} {path}: {existing} is not writable")
    return p


@contextmanager
def writing(path: str, option: str) -> Iterator[None]:
    """Turn an OSError while writing ``path`` (disk full, permissions) into a CliError naming ``option``."""
    try:
        yield
    except OSError as exc:
        raise CliError(f"{option} {path}: {exc.strerror or exc}") from None


@contextmanager
def variant_option(variant: int | None) -> Iterator[None]:
    """Names ``--variant`` in the error of a scenario whose preset has no such variant."""
    try:
        yield
    except ConfigError as exc:
        if exc.key != "variant":
            raise
        raise CliError(f"--variant {variant}: {exc.message}") from None


def read_json(path: str, option: str) -> Any:
    """The JSON document at ``path`` (UTF-8, at most 64 MiB, finite numbers); raises CliError naming ``option``."""
    p = Path(path)
    try:
        if p.is_dir():
            raise CliError(f"{option} {path}: is a directory")
        if p.stat().st_size > MAX_INPUT_BYTES:
            raise CliError(f"{option} {path}: larger than {B.human(MAX_INPUT_BYTES)}")
        text = p.read_bytes().decode("utf-8")
        return json.loads(text, parse_constant=_no_constant)
    except OSError as exc:
        raise CliError(f"{option} {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CliError(f"{option} {path}: not a UTF-8 text file (a JSON document is expected)") from None
    except json.JSONDecodeError as exc:
        raise CliError(f"{option} {path}: not valid JSON: {exc}") from None
    except RecursionError:
        raise CliError(f"{option} {path}: JSON nested too deeply") from None
    except ValueError as exc:
        raise CliError(f"{option} {path}: {exc}") from None


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not valid JSON (numbers must be finite)")


def log_budget() -> int:
    """Bytes a headless run's log may take: ``IWIP_CLI_LOG_BUDGET`` or 4 GiB."""
    text = os.environ.get("IWIP_CLI_LOG_BUDGET")
    if text is None:
        return CLI_LOG_BUDGET
    try:
        return B.parse_size(text)
    except ValueError as exc:
        raise CliError(f"IWIP_CLI_LOG_BUDGET: {exc}") from None


def check_run(duration: float, dt: float, key: str = "sim.duration") -> None:
    """Refuse (ConfigError naming ``key``, with the estimate) a run of ``duration`` s at ``dt`` s
    whose log would not fit :func:`log_budget`."""
    if not math.isfinite(duration):
        raise ConfigError(key, f"{duration!r} is not a finite duration")
    rows = B.rows_for(duration, dt)
    budget = log_budget()
    if B.log_bytes(rows) > budget:
        raise ConfigError(
            key,
            f"a run of {duration:g} s at dt = {dt:g} s would need a log of {B.describe(rows)}, beyond the "
            f"budget of {B.human(budget)} (IWIP_CLI_LOG_BUDGET; shorten the run or raise the budget)",
        )


def positive(value: float | int | None, option: str, *, allow_zero: bool = False, maximum: float | None = None) -> None:
    """Refuse a non-finite, negative (or zero) or too large number given to ``option``."""
    if value is None:
        return
    low_ok = value >= 0 if allow_zero else value > 0
    if not math.isfinite(value) or not low_ok or (maximum is not None and value > maximum):
        bound = f" and at most {maximum:g}" if maximum is not None else ""
        need = ">= 0" if allow_zero else "> 0"
        raise CliError(f"{option} {value!r}: expected a finite number {need}{bound}")


def runnable_preset(name: str | None, where: str) -> None:
    """Refuse (CliError naming ``where``) a preset that is a ``_`` base of others (not listed, not
    to be run alone) or, through :func:`load_preset`'s PresetError, one that does not load."""
    if name is None:
        return
    if name.startswith("_"):
        raise CliError(f"{where} {name!r}: a base that other presets extend, not a preset (see `iwip-lab presets`)")
    load_preset(name)


def report(message: str) -> int:
    """Print ``error: message`` (one line) on stderr; returns the exit status 2."""
    print("error: " + " ".join(message.split()), file=sys.stderr)
    return 2
