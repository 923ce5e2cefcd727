"""The run library: stored runs in one SQLite file (the standard library's ``sqlite3``, WAL mode).

A run is its identity (id, name, tags, the session and browser that made it), where it came
from (preset, reading, controller, dt s, the configuration at its start), its events (every
change with its control step), its metrics, the reason it ended (``reset``, ``forked``,
``finished``, ``diverged``; ``interrupted`` when the process that recorded it died) and its
log: rows ``first_step..steps-1`` as blocks of at most :data:`BLOCK_ROWS` rows of compressed
columns (``codec.py``). A run still being recorded has ``state = "recording"``; the rows it
has are those of its last checkpoint.

Durability: WAL with ``synchronous = NORMAL``: every committed call survives a crash of the
process (kill -9); an OS crash or power cut may lose the last commits, never corrupt the file.
Size: ``max_bytes`` bounds the compressed blocks of every run together (:meth:`prune`). Lost rows: ``losses.py``.
Secrets at rest: a run being recorded keeps its session's share key (read only by
:meth:`share_key`, cleared when the run ends): the file is owner-only (``records.py``).
States: each checkpoint may add the run's full simulation state at its last stored step
(:meth:`add_state`, a ``sim_core.engine.snapshot`` record of about 600 B, not counted in
``max_bytes``): a restarted lab and a fork go on from the nearest one, not from t = 0.
Schema: an older lab's file gains the ``share_key`` column and the ``states`` table on open; an
older lab ignores both (the number stays 1); a run without states is re-simulated from t = 0.
Thread-safe: one connection per thread; other processes (the CLI) may use the file meanwhile.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import sqlite3
import threading
import time
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim_core.config.values import to_json
from sim_core.engine.layout import COLUMNS, N_L
from sim_core.runlib.codec import decode_block, encode_block
from sim_core.runlib.losses import RowLosses
from sim_core.runlib.records import (
    ADDED,
    BLOCK_ROWS,
    INFO_SELECT,
    REASONS,
    SCHEMA_SQL,
    SCHEMA_VERSION,
    RunLibraryError,
    UnknownRunError,
    clean_name,
    clean_tags,
    default_path,
    finite,
    json_text,
    make_private_file,
    process_alive,
    run_info,
    unfinished_replay,
)


def new_run_id() -> str:
    """A fresh run id: 72 random bits, URL-safe (12 characters), never starting with ``-`` or ``_``
    (a command line would take it for an option: ``iwip-lab runs show ID``)."""
    while True:
        run_id = secrets.token_urlsafe(9)
        if run_id[0] not in "-_":
            return run_id


class RunLibrary(RowLosses):
    """The runs in one SQLite file (see the module docstring); ``path`` None: :func:`default_path`."""

    def __init__(self, path: str | Path | None = None, max_bytes: int | None = None) -> None:
        self.path = Path(path) if path is not None else default_path()
        self.max_bytes = max_bytes
        make_private_file(self.path)
        self._local = threading.local()
        self._all: list[sqlite3.Connection] = []
        self._all_lock = threading.Lock()
        con = self._con()
        con.execute("BEGIN IMMEDIATE")  # one process at a time reads and migrates the schema
        try:
            version = con.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
            if version is None:
                con.execute("INSERT INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
            elif version[0] != str(SCHEMA_VERSION):
                raise RunLibraryError("schema", f"{self.path} has schema {version[0]}, this lab reads {SCHEMA_VERSION}")
            have = {row[1] for row in con.execute("PRAGMA table_info(runs)")}
            for column, kind in ADDED.items():
                if column not in have:  # a file of an older lab: its runs have none
                    con.execute(f"ALTER TABLE runs ADD COLUMN {column} {kind}")
            con.commit()
        except BaseException:
            con.rollback()
            self.close()
            raise

    # ------------------------------------------------------------------ connections
    def _con(self) -> sqlite3.Connection:
        con: sqlite3.Connection | None = getattr(self._local, "con", None)
        if con is None:
            con = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
            con.execute("PRAGMA auto_vacuum = INCREMENTAL")  # only takes effect on a new file
            con.execute("PRAGMA journal_mode = WAL")
            con.execute("PRAGMA synchronous = NORMAL")
            con.execute("PRAGMA foreign_keys = ON")
            con.executescript(SCHEMA_SQL)
            con.isolation_level = "DEFERRED"  # `with con:` makes a transaction
            self._local.con = con
            with self._all_lock:
                self._all.append(con)
        return con

    def close(self) -> None:
        """Close every thread's connection (the library may be reopened by a new object)."""
        with self._all_lock:
            cons, self._all = self._all, []
        for con in cons:
            con.close()
        self._local = threading.local()

    # ------------------------------------------------------------------ writing
    def begin_run(
        self,
        *,
        dt: float,
        config: Mapping[str, Any],
        preset: str | None = None,
        reading: str | None = None,
        controller: str | None = None,
        session: str | None = None,
        owner: str | None = None,
        share_key: str | None = None,
        name: str | None = None,
        tags: Sequence[str] = (),
        columns: Sequence[str] = COLUMNS,
        run_id: str | None = None,
        first_step: int = 0,
    ) -> str:
        """A new run being recorded (no rows yet; its rows will start at ``first_step``); returns
        its id (``run_id``, else :func:`new_run_id`). ``share_key``: its session's (see
        :meth:`set_share_key`)."""
        run_id = run_id or new_run_id()
        now = time.time()
        label = clean_name(name) if name is not None else f"{preset or 'run'} {controller or ''}".strip()
        with self._con() as con:
            con.execute(
                "INSERT INTO runs(id, name, tags, session, owner, state, preset, reading, controller, dt, columns, "
                "config, created, updated, pid, first_step, steps, share_key) "
                "VALUES (?, ?, ?, ?, ?, 'recording', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    run_id,
                    label,
                    json_text(clean_tags(tags)),
                    session,
                    owner,
                    preset,
                    reading,
                    controller,
                    float(dt),
                    json_text(list(columns)),
                    json_text(to_json(dict(config))),
                    now,
                    now,
                    os.getpid(),
                    int(first_step),
                    int(first_step),
                    share_key,
                ),
            )
        return run_id

    def append_rows(self, run_id: str, first_step: int, rows: np.ndarray) -> None:
        """Store ``rows`` (n x the run's columns) as steps ``first_step...``; they must follow the
        stored ones (``first_step`` = the run's ``steps``). Compressed before the transaction."""
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[0] == 0:
            if rows.ndim == 2:
                return
            raise RunLibraryError("rows", f"expected rows x columns, got shape {rows.shape}")
        blobs = [
            (first_step + a, min(BLOCK_ROWS, rows.shape[0] - a), encode_block(rows[a : a + BLOCK_ROWS]))
            for a in range(0, rows.shape[0], BLOCK_ROWS)
        ]
        self.append_blocks(run_id, first_step, rows.shape[1], blobs)

    def append_blocks(self, run_id: str, first_step: int, n_columns: int, blobs: list[tuple[int, int, bytes]]) -> None:
        """Store already encoded blocks ``(first_step, n, blob)`` (see :meth:`append_rows`)."""
        with self._con() as con:
            row = con.execute("SELECT steps, columns, state FROM runs WHERE id = ?", (run_id,)).fetchone()
            if row is None:
                raise UnknownRunError(run_id)
            steps, columns, state = row
            if state != "recording":
                raise RunLibraryError("run", f"run {run_id} is finished; no rows can be added")
            if n_columns != len(json.loads(columns)):
                raise RunLibraryError("rows", f"{n_columns} columns, the run stores {len(json.loads(columns))}")
            if first_step != steps:
                raise RunLibraryError("first_step", f"rows from step {first_step}, the run has {steps} steps stored")
            n = sum(b[1] for b in blobs)
            size = sum(len(b[2]) for b in blobs)
            con.executemany(
                "INSERT INTO blocks(run_id, first_step, n, data) VALUES (?, ?, ?, ?)", [(run_id, *b) for b in blobs]
            )
            con.execute(
                "UPDATE runs SET steps = steps + ?, bytes = bytes + ?, updated = ? WHERE id = ?",
                (n, size, time.time(), run_id),
            )

    def copy_rows(self, source_run: str, run_id: str, stop_step: int, batch: int = 64) -> int:
        """Append ``source_run``'s stored rows from ``run_id``'s next step up to ``stop_step`` - 1
        to ``run_id`` (a fork's past is its parent's rows, ``server/sessions/timeline.py``): whole blocks
        copied as stored, a block cut by either end re-encoded; ``batch`` blocks per transaction.
        Stops at a gap (rows the source lost or pruned). Returns the rows copied."""
        copied = 0
        while True:
            with self._con() as con:
                dst = con.execute("SELECT steps, columns, state FROM runs WHERE id = ?", (run_id,)).fetchone()
                src = con.execute("SELECT columns FROM runs WHERE id = ?", (source_run,)).fetchone()
                if dst is None:
                    raise UnknownRunError(run_id)
                if src is None:
                    raise UnknownRunError(source_run)
                at, columns, state = dst
                if state != "recording":
                    raise RunLibraryError("run", f"run {run_id} is finished; no rows can be added")
                if src[0] != columns:
                    raise RunLibraryError("columns", f"runs {source_run} and {run_id} store different columns")
                if at >= stop_step:
                    return copied
                found = con.execute(
                    "SELECT first_step, n, data FROM blocks WHERE run_id = ? AND first_step + n > ? AND first_step < ? "
                    "ORDER BY first_step LIMIT ?",
                    (source_run, int(at), int(stop_step), int(batch)),
                ).fetchall()
                blobs: list[tuple[int, int, bytes]] = []
                for a, n, blob in found:
                    if a > at:
                        break  # a gap in the source: the copy ends here
                    lo, hi = at - a, min(n, stop_step - a)
                    if (lo, hi) == (0, n):
                        blobs.append((a, n, blob))
                    else:
                        blobs.append((at, hi - lo, encode_block(decode_block(blob)[lo:hi])))
                    at = a + hi
                if not blobs:
                    return copied
                con.executemany(
                    "INSERT INTO blocks(run_id, first_step, n, data) VALUES (?, ?, ?, ?)", [(run_id, *b) for b in blobs]
                )
                n_rows = sum(b[1] for b in blobs)
                con.execute(
                    "UPDATE runs SET steps = steps + ?, bytes = bytes + ?, updated = ? WHERE id = ?",
                    (n_rows, sum(len(b[2]) for b in blobs), time.time(), run_id),
                )
                copied += n_rows
                if len(blobs) < len(found):
                    return copied

    def add_events(self, run_id: str, events: Iterable[Mapping[str, Any]]) -> None:
        """Append ``events`` (JSON objects with at least ``step``) to the run's, in order."""
        items = [dict(e) for e in events]
        if not items:
            return
        for i, e in enumerate(items):
            if isinstance(e.get("step"), bool) or not isinstance(e.get("step"), int) or e["step"] < 0:
                raise RunLibraryError(f"events[{i}].step", f"expected a whole number >= 0, got {e.get('step')!r}")
        with self._con() as con:
            row = con.execute("SELECT events FROM runs WHERE id = ?", (run_id,)).fetchone()
            if row is None:
                raise UnknownRunError(run_id)
            seq = int(row[0])
            con.executemany(
                "INSERT INTO events(run_id, seq, step, data) VALUES (?, ?, ?, ?)",
                [(run_id, seq + i, e["step"], json_text(finite(e))) for i, e in enumerate(items)],
            )
            con.execute(
                "UPDATE runs SET events = events + ?, updated = ? WHERE id = ?", (len(items), time.time(), run_id)
            )

    def add_state(self, run_id: str, step: int, events: int, data: bytes) -> None:
        """Keep ``data``, the run's state record at step ``step`` holding its first ``events`` set/push
        events (``sim_core.engine.snapshot``; stored after those rows and events), replacing one there."""
        with self._con() as con:
            row = con.execute("SELECT state FROM runs WHERE id = ?", (run_id,)).fetchone()
            if row is None:
                raise UnknownRunError(run_id)
            if row[0] != "recording":
                raise RunLibraryError("run", f"run {run_id} is finished; no state can be added")
            con.execute(
                "INSERT OR REPLACE INTO states(run_id, step, events, data) VALUES (?, ?, ?, ?)",
                (run_id, int(step), int(events), bytes(data)),
            )

    def iter_states(self, run_id: str, stop_step: int | None = None) -> Iterator[tuple[int, int, bytes]]:
        """The run's states ``(step, events, record)`` at steps <= ``stop_step`` (None: all), newest first, lazily."""
        cur = self._con().execute(
            "SELECT step, events, data FROM states WHERE run_id = ? AND step <= ? ORDER BY step DESC",
            (run_id, 2**62 if stop_step is None else int(stop_step)),
        )
        for step, events, data in cur:
            yield int(step), int(events), bytes(data)

    def update_run(
        self,
        run_id: str,
        *,
        metrics: Mapping[str, Any] | None = None,
        owner: str | None = None,
        members: Collection[str] | None = None,
        lost_rows: int = 0,
    ) -> None:
        """Checkpoint bookkeeping: the latest metrics, the owner once known, the browsers that
        joined its session by a share link (``members``: the whole set, None: unchanged), rows
        given up (``lost_rows``)."""
        with self._con() as con:
            sets = ["updated = ?", "lost_rows = lost_rows + ?"]
            args: list[Any] = [time.time(), int(lost_rows)]
            if metrics is not None:
                sets.append("metrics = ?")
                args.append(json_text(finite(dict(metrics))))
            if owner is not None:
                sets.append("owner = ?")
                args.append(owner)
            cur = con.execute(f"UPDATE runs SET {', '.join(sets)} WHERE id = ?", (*args, run_id))
            if cur.rowcount == 0:
                raise UnknownRunError(run_id)
            if members is not None:
                con.execute("DELETE FROM members WHERE run_id = ?", (run_id,))
                con.executemany("INSERT INTO members VALUES (?, ?)", [(run_id, m) for m in sorted(set(members))])

    def set_share_key(self, run_id: str, key: str | None) -> None:
        """Keep ``key``, the share key of the session recording the run (None: it has none, or
        it was revoked), for a restarted lab (``server/runs/restore.py``); only :meth:`share_key`
        reads it back."""
        with self._con() as con:
            cur = con.execute("UPDATE runs SET share_key = ? WHERE id = ?", (key, run_id))
            if cur.rowcount == 0:
                raise UnknownRunError(run_id)

    def forget_share_keys(self, run_ids: Iterable[str]) -> None:
        """Clear the share keys of ``run_ids`` (interrupted runs no lab will restore)."""
        with self._con() as con:
            con.executemany("UPDATE runs SET share_key = NULL WHERE id = ?", [(r,) for r in run_ids])

    def finish_run(
        self,
        run_id: str,
        *,
        reason: str,
        metrics: Mapping[str, Any] | None = None,
        replay: Mapping[str, Any] | None = None,
    ) -> None:
        """End the recording: ``reason`` one of :data:`REASONS`, the final metrics and replay
        document; its share key is cleared."""
        if reason not in REASONS:
            raise RunLibraryError("reason", f"expected one of {', '.join(REASONS)}, got {reason!r}")
        now = time.time()
        with self._con() as con:
            cur = con.execute(
                "UPDATE runs SET state = 'stored', reason = ?, metrics = COALESCE(?, metrics), replay = ?, "
                "finished = ?, updated = ?, share_key = NULL WHERE id = ?",  # a finished run needs no key
                (
                    reason,
                    json_text(finite(dict(metrics))) if metrics is not None else None,
                    json_text(finite(dict(replay))) if replay is not None else None,
                    now,
                    now,
                    run_id,
                ),
            )
            if cur.rowcount == 0:
                raise UnknownRunError(run_id)
        self.prune()

    def recover(self, mine: Callable[[str | None], bool] | None = None) -> list[str]:
        """Mark runs left ``recording`` by a process that is gone (kill -9, crash) as stored with
        reason ``interrupted``; their rows are those of their last checkpoint. ``mine(session)``:
        only the runs of the sessions it accepts (a lab of several processes: each recovers its
        own). Returns their ids."""
        con = self._con()
        gone = []
        for run_id, pid, session in con.execute(
            "SELECT id, pid, session FROM runs WHERE state = 'recording'"
        ).fetchall():
            if mine is not None and not mine(session):
                continue
            if pid is None or pid == os.getpid() or not process_alive(int(pid)):
                gone.append(run_id)
        if gone:
            now = time.time()
            with con:
                con.executemany(
                    "UPDATE runs SET state = 'stored', reason = 'interrupted', finished = ?, updated = ? WHERE id = ?",
                    [(now, now, r) for r in gone],
                )
        return gone

    def reopen(self, run_id: str) -> None:
        """Record an ``interrupted`` run again, in this process (a restarted lab gives its session
        back: ``server/runs/restore.py``): its next rows follow its stored steps."""
        with self._con() as con:
            cur = con.execute(
                "UPDATE runs SET state = 'recording', reason = NULL, finished = NULL, pid = ?, updated = ? "
                "WHERE id = ? AND state = 'stored' AND reason = 'interrupted'",
                (os.getpid(), time.time(), run_id),
            )
            if cur.rowcount == 0:
                raise RunLibraryError("run", f"run {run_id} is not an interrupted run")

    # ------------------------------------------------------------------ edits
    def delete(self, run_id: str) -> None:
        """Delete a stored run (a run being recorded cannot be deleted: RunLibraryError)."""
        with self._con() as con:
            row = con.execute("SELECT state FROM runs WHERE id = ?", (run_id,)).fetchone()
            if row is None:
                raise UnknownRunError(run_id)
            if row[0] == "recording":
                raise RunLibraryError("run", f"run {run_id} is still being recorded; reset or delete its session first")
            con.execute("DELETE FROM runs WHERE id = ?", (run_id,))
        self._vacuum()

    def rename(self, run_id: str, name: str) -> None:
        """Give the run a new name (1-200 characters)."""
        self._set(run_id, "name", clean_name(name))

    def tag(self, run_id: str, tags: Sequence[str]) -> None:
        """Replace the run's tags (see :func:`clean_tags`)."""
        self._set(run_id, "tags", json_text(clean_tags(tags)))

    def _set(self, run_id: str, column: str, value: Any) -> None:
        with self._con() as con:
            cur = con.execute(f"UPDATE runs SET {column} = ?, updated = ? WHERE id = ?", (value, time.time(), run_id))
            if cur.rowcount == 0:
                raise UnknownRunError(run_id)

    # ------------------------------------------------------------------ size
    def total_bytes(self) -> int:
        """Compressed bytes of every stored block, B (what ``max_bytes`` bounds)."""
        return int(self._con().execute("SELECT COALESCE(SUM(bytes), 0) FROM runs").fetchone()[0])

    def prune(self) -> list[str]:
        """Keep the blocks within ``max_bytes``: delete the oldest stored runs first; if the runs
        being recorded alone exceed it, drop the oldest blocks of the largest (its ``first_step``
        moves on: those rows are gone, its configuration and events stay). Returns deleted ids."""
        if self.max_bytes is None:
            return []
        con = self._con()
        deleted: list[str] = []
        total = self.total_bytes()
        if total <= self.max_bytes:
            return deleted
        for run_id, size in con.execute(
            "SELECT id, bytes FROM runs WHERE state = 'stored' ORDER BY COALESCE(finished, created), created"
        ).fetchall():
            if total <= self.max_bytes:
                break
            with con:
                con.execute("DELETE FROM runs WHERE id = ?", (run_id,))
            deleted.append(run_id)
            total -= int(size)
        while total > self.max_bytes:
            row = con.execute(
                "SELECT id FROM runs WHERE state = 'recording' AND bytes > 0 ORDER BY bytes DESC LIMIT 1"
            ).fetchone()
            if row is None:
                break
            with con:
                blk = con.execute(
                    "SELECT rowid, first_step, n, length(data) FROM blocks WHERE run_id = ? ORDER BY first_step LIMIT 1",
                    (row[0],),
                ).fetchone()
                if blk is None:
                    break
                con.execute("DELETE FROM blocks WHERE rowid = ?", (blk[0],))
                con.execute(
                    "UPDATE runs SET first_step = ?, bytes = bytes - ? WHERE id = ?", (blk[1] + blk[2], blk[3], row[0])
                )
            total -= int(blk[3])
        self._vacuum()
        return deleted

    def _vacuum(self) -> None:
        self._con().execute("PRAGMA incremental_vacuum")

    # ------------------------------------------------------------------ reading
    def list_runs(self, visible_to: str | None = None) -> list[dict[str, Any]]:
        """Every run, newest first, as :meth:`get_run` gives it; ``visible_to``: only the runs of
        that browser identity and the public ones (no owner: the shared ``default`` session's)."""
        sql = f"SELECT {INFO_SELECT} FROM runs"
        args: tuple[Any, ...] = ()
        if visible_to is not None:
            sql += " WHERE owner IS NULL OR owner = ?"
            args = (visible_to,)
        rows = self._con().execute(sql + " ORDER BY created DESC", args).fetchall()
        return [run_info(r) for r in rows]

    def get_run(self, run_id: str, visible_to: str | None = None) -> dict[str, Any]:
        """One run's description: id, name, tags, session, state (``recording``/``stored``),
        reason, preset, reading, controller, dt (s), first_step and steps (rows first_step..
        steps-1 are stored), t_start and duration (s), lost_rows, bytes (compressed), events
        (count), created/updated/finished (Unix s), metrics, config (at the run's start)."""
        row = self._row(run_id, visible_to, f"{INFO_SELECT}, config")
        info = run_info(row[:-1])
        info["config"] = json.loads(row[-1])
        return info

    def owner(self, run_id: str) -> str | None:
        """The browser identity that owns the run (None: public)."""
        owner: str | None = self._row(run_id, None, "owner")[0]
        return owner

    def members(self, run_id: str) -> list[str]:
        """The browser identities that had joined the run's session by a share link (sorted)."""
        rows = self._con().execute("SELECT browser FROM members WHERE run_id = ? ORDER BY browser", (run_id,))
        return [str(r[0]) for r in rows.fetchall()]

    def share_key(self, run_id: str) -> str | None:
        """The share key the run's session had when it was last recorded (None: none; a
        finished run has none). A secret: for ``server/runs/restore.py`` only."""
        key: str | None = self._row(run_id, None, "share_key")[0]
        return key

    def recorded_by(self, run_id: str) -> int | None:
        """The id of the process that recorded the run last (None: not known)."""
        pid = self._row(run_id, None, "pid")[0]
        return int(pid) if pid is not None else None

    def _row(self, run_id: str, visible_to: str | None, fields: str) -> tuple[Any, ...]:
        sql = f"SELECT {fields} FROM runs WHERE id = ?"
        args: tuple[Any, ...] = (run_id,)
        if visible_to is not None:
            sql += " AND (owner IS NULL OR owner = ?)"
            args = (run_id, visible_to)
        row = self._con().execute(sql, args).fetchone()
        if row is None:
            raise UnknownRunError(run_id)
        return tuple(row)

    def columns(self, run_id: str) -> list[str]:
        """The names of the run's stored columns, in order."""
        names: list[str] = json.loads(self._row(run_id, None, "columns")[0])
        return names

    def iter_rows(
        self, run_id: str, first_step: int = 0, stop_step: int | None = None, columns: Sequence[str] | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        """``(first_step, rows)`` blocks of steps ``first_step..stop_step-1`` that are stored, in
        order; ``columns``: names (default ``layout.COLUMNS``; one not stored comes back NaN)."""
        stored = self.columns(run_id)
        wanted = list(COLUMNS if columns is None else columns)
        index = {name: j for j, name in enumerate(stored)}
        picks = [index[c] for c in wanted if c in index]
        where = [i for i, c in enumerate(wanted) if c in index]
        stop = math.inf if stop_step is None else stop_step
        cur = self._con().execute(
            "SELECT first_step, n, data FROM blocks WHERE run_id = ? AND first_step + n > ? "
            "AND first_step < ? ORDER BY first_step",
            (run_id, int(first_step), stop if stop != math.inf else 2**62),
        )
        for a, n, blob in cur:
            lo = max(first_step - a, 0)
            hi = int(min(n, stop - a))
            part = decode_block(blob, picks)[lo:hi]
            if len(where) == len(wanted):
                yield a + lo, part
            else:
                out = np.full((part.shape[0], len(wanted)), np.nan)
                out[:, where] = part
                yield a + lo, out

    def rows(
        self, run_id: str, first_step: int = 0, stop_step: int | None = None, columns: Sequence[str] | None = None
    ) -> np.ndarray:
        """The stored rows of steps ``first_step..stop_step-1`` (rows x columns, default every
        column of ``layout.COLUMNS``); rows pruned off the run's start are not there (see its
        ``first_step``)."""
        parts = [p for _a, p in self.iter_rows(run_id, first_step, stop_step, columns)]
        return np.concatenate(parts) if parts else np.empty((0, N_L if columns is None else len(columns)))

    def events(self, run_id: str) -> list[dict[str, Any]]:
        """The run's events in order (JSON objects as the session's stream gives them)."""
        self._row(run_id, None, "id")
        cur = self._con().execute("SELECT data FROM events WHERE run_id = ? ORDER BY seq", (run_id,))
        return [json.loads(r[0]) for r in cur]

    def replay_document(self, run_id: str) -> dict[str, Any]:
        """The run's replay document (``sim_core.engine.simulation.replay``): the one stored when it
        finished, else (interrupted, still recording) its start configuration, its set/push
        events and its stored steps."""
        stored, preset, reading, config, steps, dt = self._row(
            run_id, None, "replay, preset, reading, config, steps, dt"
        )
        if stored:
            doc: dict[str, Any] = json.loads(stored)
            return doc
        return unfinished_replay(preset, reading, json.loads(config), self.events(run_id), steps, dt)
