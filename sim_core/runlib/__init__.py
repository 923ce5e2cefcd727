"""The run library: runs stored in an embedded SQLite database (``store.py``) as compressed
columns (``codec.py``), written off the caller's thread by a bounded queue (``writer.py``)."""

from __future__ import annotations

from sim_core.runlib.damage import DamagedLibraryError, DamagedRunError
from sim_core.runlib.records import REASONS, RunLibraryError, UnknownRunError, default_path, mat_meta
from sim_core.runlib.store import RunLibrary
from sim_core.runlib.writer import CheckpointWriter

__all__ = [
    "REASONS",
    "CheckpointWriter",
    "DamagedLibraryError",
    "DamagedRunError",
    "RunLibrary",
    "RunLibraryError",
    "UnknownRunError",
    "default_path",
    "mat_meta",
]
