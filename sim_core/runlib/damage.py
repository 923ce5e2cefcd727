"""A damaged run library: read errors named by their run, salvaged listings and the file's check.

Damage is what SQLite reports as a corrupt or foreign file (``SQLITE_CORRUPT``,
``SQLITE_NOTADB``, a foreign key a damaged page broke) and a stored block the codec refuses
(``codec.py``: each column is a Zstandard frame with its content checksum, XXH64's low 32
bits, or, in the ``IWC2`` blobs of earlier versions, a zlib stream with its Adler-32; a
damaged header breaks the frames' bounds or their lengths). SQLite itself checks the
b-trees (``PRAGMA integrity_check``) but not the bytes of a blob: the codec's checksums do.
A run whose row, events or blocks raise either is *damaged* (:class:`DamagedRunError`); the
other runs of the file read as before. :func:`check` lists every damaged run and what
SQLite's ``integrity_check`` says, reading the file only.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from sim_core.runlib.codec import CodecError, decode_block
from sim_core.runlib.records import RunLibraryError, UnknownRunError

if TYPE_CHECKING:
    from sim_core.runlib.store import RunLibrary

T = TypeVar("T")
CORRUPT_CODES = (sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB)
INTEGRITY_LINES = 100  # most messages of PRAGMA integrity_check kept (its own default, 100)
SHOWN = 5  # of them, the most a report prints
SUSPECTS = (sqlite3.DatabaseError, ValueError, struct.error)  # what a damage raises (is_damage tells which)


class DamagedRunError(RunLibraryError):
    """A run the library file holds damaged (its row, events or a block): ``run_id``, ``detail``."""

    def __init__(self, run_id: str, detail: str) -> None:
        super().__init__("run", f"run {run_id} is damaged in the run library ({detail}); delete it")
        self.run_id = run_id
        self.detail = detail

    def __reduce__(self) -> tuple[type, tuple[str, str]]:  # (raised in a worker process, re-raised in the lab)
        return type(self), (self.run_id, self.detail)


class DamagedLibraryError(RunLibraryError):
    """A library file that is not a readable SQLite run library (its header or schema damaged)."""

    def __init__(self, path: Path | str, detail: str) -> None:
        super().__init__("library", f"{path} is damaged or not a run library ({detail}); see `iwip-lab runs check`")
        self.path = str(path)
        self.detail = detail

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        return type(self), (self.path, self.detail)


def is_damage(exc: BaseException) -> bool:
    """Whether ``exc`` says that the file's bytes are damaged (not a lock, a full disk, a bad request)."""
    if isinstance(exc, sqlite3.ProgrammingError | sqlite3.InterfaceError):
        return False  # a misuse (a closed connection), not the file's bytes
    if isinstance(exc, sqlite3.DatabaseError):  # no code: raised by the module itself (a text not UTF-8)
        code = getattr(exc, "sqlite_errorcode", None)
        return code is None or (code & 0xFF) in CORRUPT_CODES
    return isinstance(exc, CodecError | struct.error | json.JSONDecodeError | UnicodeDecodeError)


@contextlib.contextmanager
def reading(run_id: str) -> Iterator[None]:
    """Raise a damage met inside as :class:`DamagedRunError` naming ``run_id`` (others pass)."""
    try:
        yield
    except SUSPECTS as exc:
        if isinstance(exc, RunLibraryError) or not is_damage(exc):
            raise
        raise DamagedRunError(run_id, describe(exc)) from None


def guarded(run_id: str, items: Iterable[T]) -> Iterator[T]:
    """``items`` (a lazy read of run ``run_id``) with a damage met while iterating as :class:`DamagedRunError`."""
    with reading(run_id):
        yield from items


def verify_rows(library: RunLibrary, run_id: str, first_step: int = 0, stop_step: int | None = None) -> None:
    """Decode every stored block of run ``run_id``'s steps ``first_step..stop_step-1`` (the codec's
    checksums), a block at a time: a damaged run is found before a streamed answer's first byte."""
    for _step, _rows in guarded(run_id, library.iter_rows(run_id, first_step, stop_step)):
        pass


def describe(exc: BaseException) -> str:
    """One line naming a damage: SQLite's message, or the codec's."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{'SQLite: ' if isinstance(exc, sqlite3.Error) else ''}{text}"


def opened(path: Path | str, open_library: Callable[[], T]) -> T:
    """``open_library()`` (a ``RunLibrary`` of ``path``), a damaged file raised as :class:`DamagedLibraryError`."""
    try:
        return open_library()
    except sqlite3.DatabaseError as exc:
        if not is_damage(exc):
            raise
        raise DamagedLibraryError(path, describe(exc)) from None


# ---------------------------------------------------------------------------------- check
@dataclass
class CheckReport:
    """What :func:`check` found: SQLite's ``integrity_check`` lines (empty: ``ok``), damaged runs
    (id -> what is damaged), the runs and blocks read, and a file SQLite cannot open at all."""

    sqlite: list[str] = field(default_factory=list)
    damaged: dict[str, str] = field(default_factory=dict)
    runs: int = 0
    blocks: int = 0
    unreadable: str | None = None

    @property
    def clean(self) -> bool:
        """No damage found."""
        return self.unreadable is None and not self.sqlite and not self.damaged

    def lines(self) -> list[str]:
        """The report as lines of text (one per finding, then a summary)."""
        if self.unreadable is not None:
            return [f"damaged: the file: {self.unreadable}"]
        out = [f"damaged: sqlite: {m}" for m in self.sqlite[:SHOWN]]
        if len(self.sqlite) > SHOWN:
            out.append(
                f"damaged: sqlite: {len(self.sqlite) - SHOWN} more findings (`sqlite3 FILE 'PRAGMA integrity_check'`)"
            )
        out += [f"damaged: run {run}: {why}" for run, why in sorted(self.damaged.items())]
        state = "clean" if self.clean else f"{len(self.damaged)} damaged runs, {len(self.sqlite)} SQLite findings"
        return [*out, f"{self.runs} runs, {self.blocks} blocks checked: {state}"]


def check(path: Path | str) -> CheckReport:
    """Check the library file ``path`` (read only): SQLite's ``integrity_check``, then every run's
    row and events and every stored block decoded (the codec's checksums), one block in memory at
    a time (at most ``BLOCK_ROWS`` rows, about 1 MB)."""
    report = CheckReport()
    try:
        con = sqlite3.connect(f"{Path(path).resolve().as_uri()}?mode=ro", uri=True, timeout=30.0)
    except sqlite3.Error as exc:
        report.unreadable = describe(exc)
        return report
    try:
        found = [line for r in con.execute(f"PRAGMA integrity_check({INTEGRITY_LINES})") for line in r[0].splitlines()]
        report.sqlite = [line for line in found if line not in ("ok", "*** in database main ***")]
        ids = [r[0] for r in con.execute("SELECT id FROM runs ORDER BY id")]
    except sqlite3.DatabaseError as exc:
        if not report.sqlite:
            report.unreadable = describe(exc)
        con.close()
        return report
    try:
        for run_id in ids:
            report.runs += 1
            try:
                report.blocks += _check_run(con, run_id)
            except SUSPECTS as exc:
                if not is_damage(exc):
                    raise
                report.damaged[run_id] = describe(exc)
    finally:
        con.close()
    return report


def _check_run(con: sqlite3.Connection, run_id: str) -> int:
    """Read run ``run_id``'s row, events, states and decode each of its blocks; returns the blocks read."""
    row = con.execute("SELECT columns, tags, config, replay, metrics FROM runs WHERE id = ?", (run_id,)).fetchone()
    if row is None:
        raise CodecError("the row of an indexed id is missing")
    width = len(json.loads(row[0]))
    for text in row[1:]:
        if text is not None:
            json.loads(text)
    for (data,) in con.execute("SELECT data FROM events WHERE run_id = ?", (run_id,)):
        json.loads(data)
    con.execute("SELECT count(*), sum(length(data)) FROM states WHERE run_id = ?", (run_id,)).fetchone()
    count = 0
    for first, n, blob in con.execute(
        "SELECT first_step, n, data FROM blocks WHERE run_id = ? ORDER BY first_step", (run_id,)
    ):
        rows = decode_block(bytes(blob))
        if rows.shape != (n, width):
            raise CodecError(
                f"the block at step {first} holds {rows.shape[0]} x {rows.shape[1]}, expected {n} x {width}"
            )
        count += 1
    return count


# ---------------------------------------------------------------------------------- delete
def delete_damaged(path: Path | str, run_id: str) -> int:
    """Delete run ``run_id`` whose cascading delete met damage (``RunLibrary.delete`` raised): its
    members, events, states and blocks one by one, then its row, on a connection of its own without
    foreign keys. A run still being recorded (when its state reads) is refused (RunLibraryError);
    a row that does not delete stays, unreachable. Returns the blocks left behind."""
    con = sqlite3.connect(path, timeout=30.0, isolation_level=None)
    try:
        con.execute("PRAGMA foreign_keys = OFF")
        with contextlib.suppress(sqlite3.DatabaseError):
            state = con.execute("SELECT state FROM runs WHERE id = ?", (run_id,)).fetchone()
            if state is not None and state[0] == "recording":
                raise RunLibraryError("run", f"run {run_id} is still being recorded; reset or delete its session first")
        for table in ("members", "events", "states"):
            with contextlib.suppress(sqlite3.DatabaseError):
                con.execute(f"DELETE FROM {table} WHERE run_id = ?", (run_id,))
        left = 0
        try:
            blocks = [r[0] for r in con.execute("SELECT rowid FROM blocks WHERE run_id = ?", (run_id,))]
        except sqlite3.DatabaseError:
            blocks = []
            left += 1
        for rowid in blocks:
            try:
                con.execute("DELETE FROM blocks WHERE rowid = ?", (rowid,))
            except sqlite3.DatabaseError:
                left += 1
        try:
            if con.execute("DELETE FROM runs WHERE id = ?", (run_id,)).rowcount == 0:
                raise UnknownRunError(run_id)
        except sqlite3.DatabaseError as exc:
            raise DamagedRunError(run_id, f"{describe(exc)}; it cannot be deleted in place") from None
        return left
    finally:
        con.close()


def run_ids(path: Path | str) -> list[str]:
    """The ids of every run in the file (from the ids' own index where the table is damaged)."""
    con = sqlite3.connect(path, timeout=30.0)
    try:
        return [r[0] for r in con.execute("SELECT id FROM runs INDEXED BY sqlite_autoindex_runs_1 ORDER BY id")]
    finally:
        con.close()


def readable_runs(library: RunLibrary, visible_to: str | None = None) -> tuple[list[dict[str, Any]], list[str]]:
    """(the runs ``library.list_runs(visible_to)`` gives, the ids of those whose row is damaged):
    where the listing meets damage, each run is read on its own and the damaged ones left out."""
    try:
        return library.list_runs(visible_to=visible_to), []
    except SUSPECTS as exc:
        if isinstance(exc, RunLibraryError) or not is_damage(exc):
            raise
    try:
        ids = run_ids(library.path)
    except sqlite3.DatabaseError as exc:
        if not is_damage(exc):
            raise
        raise DamagedLibraryError(library.path, f"its runs cannot be listed: {describe(exc)}") from None
    runs: list[dict[str, Any]] = []
    damaged: list[str] = []
    for run_id in ids:
        try:
            with reading(run_id):
                info = library.get_run(run_id, visible_to=visible_to)
            runs.append({k: v for k, v in info.items() if k != "config"})  # as list_runs gives it
        except UnknownRunError:
            continue  # deleted meanwhile, or not visible to the asker
        except DamagedRunError:
            damaged.append(run_id)
    runs.sort(key=lambda r: r["created"], reverse=True)
    return runs, damaged
