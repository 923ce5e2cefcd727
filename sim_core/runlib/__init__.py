"""The run library: runs stored in an embedded SQLite database (``store.py``) as compressed
columns (``codec.py``), written off the caller's thread by a bounded queue (``writer.py``)."""

from __future__ import annotations

from .store import REASONS, RunLibrary, RunLibraryError, UnknownRunError, default_path, mat_meta
from .writer import CheckpointWriter

__all__ = [
    "REASONS",
    "CheckpointWriter",
    "RunLibrary",
    "RunLibraryError",
    "UnknownRunError",
    "default_path",
    "mat_meta",
]
