"""A worker process's open run-library files (a few, least recently used closed) and the check of a stored run's blocks there."""

from __future__ import annotations

from sim_core.runlib import RunLibrary
from sim_core.runlib.damage import verify_rows

OPEN_LIBRARIES = 4  # library files one worker keeps open (the least recently used is closed beyond)
_libraries: dict[str, RunLibrary] = {}  # this worker's open library files, by path, least recently used first


def library(path: str) -> RunLibrary:
    """The library file ``path`` opened in this worker process (SQLite in WAL mode: its reads
    never block the lab's writer); kept open for the next call."""
    found = _libraries.pop(path, None) or RunLibrary(path)
    _libraries[path] = found
    while len(_libraries) > OPEN_LIBRARIES:
        _libraries.pop(next(iter(_libraries))).close()
    return found


def verify_span(path: str, run_id: str, first_step: int, stop_step: int) -> None:
    """Decode every stored block of run ``run_id``'s steps ``first_step..stop_step-1`` in this
    worker (the codec's checksums): a damaged run raises
    :class:`~sim_core.runlib.damage.DamagedRunError` (picklable: 409 in the lab)."""
    verify_rows(library(path), run_id, first_step, stop_step)
