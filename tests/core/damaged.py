"""A real run library damaged deterministically, for the damaged-library tests (core, CLI, HTTP).

:func:`damaged_library` stores ``RUNS`` finished public runs, then damages two of them in
the file, found by their own bytes: one has 64 bytes inside a stored column overwritten (the
b-trees intact: only the codec's checksum sees it), the other a whole 4 KiB page of its
blocks overwritten (its overflow chain broken: SQLite sees it). Both with a fixed seed.
"""

from __future__ import annotations

import io
import random
import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_core.engine import layout as Lo
from sim_core.io.logcsv import write_csv
from sim_core.runlib import RunLibrary

RUNS = 4
ROWS = 4600  # two blocks a run (BLOCK_ROWS = 4096): the second is damaged
SEED = 28
PAGE = 4096  # SQLite's default page size, B


@dataclass
class Damaged:
    """The damaged file, every run's id and its CSV before the damage, and the ids damaged."""

    path: Path
    csv: dict[str, str]
    content: str  # a column's bytes overwritten
    page: str  # a page of its blocks overwritten

    @property
    def damaged(self) -> set[str]:
        """The ids of the damaged runs."""
        return {self.content, self.page}

    @property
    def intact(self) -> list[str]:
        """The ids of the runs left intact."""
        return sorted(set(self.csv) - self.damaged)


def _csv(rows: np.ndarray) -> str:
    buf = io.StringIO()
    write_csv(rows, buf)
    return buf.getvalue()


def damaged_library(path: Path) -> Damaged:
    """Store ``RUNS`` runs at ``path`` and damage two (see the module docstring)."""
    rng = np.random.default_rng(SEED)
    lib = RunLibrary(path)
    csv: dict[str, str] = {}
    blobs: dict[str, bytes] = {}
    for i in range(RUNS):
        rows = np.cumsum(rng.normal(size=(ROWS, Lo.N_L)), axis=0) * 1e-3
        rows[:, Lo.L_T] = np.arange(ROWS) * 1e-3
        run = lib.begin_run(dt=1e-3, config={"plant.m": 1.0}, preset="sim-s1-case1", controller="astw", name=f"r{i}")
        lib.append_rows(run, 0, rows)
        lib.add_events(run, [{"step": 0, "t": 0.0, "kind": "set", "changes": {"controller.astw.mu": 0.01 * i}}])
        lib.finish_run(run, reason="reset", metrics={"ise": 0.5})
        csv[run] = _csv(rows)
    lib.close()  # the last connection checkpoints the WAL into the file
    con = sqlite3.connect(path)
    for run, blob in con.execute("SELECT run_id, data FROM blocks WHERE first_step = 4096"):
        blobs[run] = bytes(blob)
    con.close()
    content, page = sorted(csv)[:2]
    data = bytearray(path.read_bytes())
    rnd = random.Random(SEED)
    at = _find(data, blobs[content][len(blobs[content]) // 2 :][:64])
    data[at : at + 64] = rnd.randbytes(64)
    at = _find(data, blobs[page][len(blobs[page]) // 2 :][:64])
    start = at - at % PAGE
    data[start : start + PAGE] = rnd.randbytes(PAGE)
    path.write_bytes(bytes(data))
    return Damaged(path=path, csv=csv, content=content, page=page)


def _find(data: bytearray, needle: bytes) -> int:
    at = data.find(needle)
    assert at > 0 and data.find(needle, at + 1) < 0, "a block's bytes are not once in the file"
    return at
