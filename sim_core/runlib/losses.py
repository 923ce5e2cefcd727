"""Rows a run lost (not written: the disk stayed full past the writer's budget): their step ranges in the library."""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Sequence

from sim_core.runlib.records import UnknownRunError, json_text

SQLITE_MAX_PAGES = 2**31 - 2  # SQLite's largest max_page_count, pages


def record_loss(con: sqlite3.Connection, run_id: str, first_step: int, stop_step: int) -> None:
    """In ``con``'s transaction: steps ``first_step..stop_step-1`` of the run are lost; its
    ``steps`` move on to ``stop_step``, ``lost_rows`` counts them, ``lost_ranges`` (a JSON list
    of ``[first, stop)`` step pairs, a stretch of losses one pair) says which."""
    found = con.execute("SELECT lost_ranges FROM runs WHERE id = ?", (run_id,)).fetchone()
    ranges: list[list[int]] = json.loads(found[0]) if found and found[0] else []
    if ranges and ranges[-1][1] == first_step:
        ranges[-1][1] = stop_step
    else:
        ranges.append([first_step, stop_step])
    con.execute(
        "UPDATE runs SET steps = ?, lost_rows = lost_rows + ?, lost_ranges = ?, updated = ? WHERE id = ?",
        (stop_step, stop_step - first_step, json_text(ranges), time.time(), run_id),
    )


def lost_within(lost_ranges: Sequence[Sequence[int]], first_step: int, stop_step: int) -> list[list[int]]:
    """The parts of ``lost_ranges`` (``[first, stop)`` step pairs) inside steps ``first_step..stop_step-1``."""
    out = []
    for a, b in lost_ranges:
        lo, hi = max(int(a), first_step), min(int(b), stop_step)
        if hi > lo:
            out.append([lo, hi])
    return out


def merged(ranges: Sequence[Sequence[int]]) -> list[list[int]]:
    """``[first, stop)`` step pairs sorted, overlapping or touching ones joined."""
    out: list[list[int]] = []
    for a, b in sorted((int(a), int(b)) for a, b in ranges):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


class RowLosses:
    """The library's side of lost rows (a part of :class:`sim_core.runlib.store.RunLibrary`) and
    its full-disk seam (:meth:`limit_pages`)."""

    _all: list[sqlite3.Connection]
    _all_lock: threading.Lock

    def _con(self) -> sqlite3.Connection:
        raise NotImplementedError

    def lose_rows(self, run_id: str, stop_step: int) -> None:
        """Record the run's rows from its stored steps up to ``stop_step`` - 1 as lost
        (:func:`record_loss`); nothing when it already has those steps."""
        with self._con() as con:
            row = con.execute("SELECT steps FROM runs WHERE id = ?", (run_id,)).fetchone()
            if row is None:
                raise UnknownRunError(run_id)
            if int(row[0]) < stop_step:
                record_loss(con, run_id, int(row[0]), int(stop_step))

    def limit_pages(self, pages: int | None) -> int:
        """Cap the file at ``pages`` database pages on every open connection (``PRAGMA
        max_page_count``; None: SQLite's largest), so a write beyond fails with SQLite's own
        "database or disk is full", as on a full disk (a seam for tests and drills; SQLite never
        caps below the file's size). Returns the cap in force, pages."""
        value = SQLITE_MAX_PAGES if pages is None else max(1, int(pages))
        with self._all_lock:
            cons = list(self._all)
        for con in cons:
            con.execute(f"PRAGMA max_page_count = {value}")
        return int(self._con().execute(f"PRAGMA max_page_count = {value}").fetchone()[0])

    def page_count(self) -> int:
        """The file's size, database pages (``PRAGMA page_count``)."""
        return int(self._con().execute("PRAGMA page_count").fetchone()[0])
