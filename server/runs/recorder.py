"""The server's side of the run library: the store (library + writer thread) and each session's recorder.

Every run a session makes is recorded while it runs: every ``runlib_checkpoint`` s of wall
clock the loop hands the new rows (a view, no copy), events and metrics to the library's
writer thread (``sim_core/runlib/writer.py``) and goes on; the thread compresses and commits
them. A crash of the server therefore loses at most the last checkpoint interval of a live
run (plus what the writer had not committed yet). With the rows and events, each checkpoint
hands over the run's full simulation state at its last stored step, the running metrics in
it (``Simulation.capture_state``; the last :data:`STATES_IN_MEMORY` are kept here too): a
restarted lab (``server/runs/restore.py``) and a fork (``server/sessions/timeline.py``) go on
from the nearest one instead of re-simulating from t = 0. The run is *archived* (finished, with its
reason) when it is reset, forked, finished (its session deleted, the server stopped) or has
diverged; the session then records a new run.

With the library the session's in-memory log is a window (``log_window`` s): rows before
``min(saved, published)`` may be dropped from memory (``Simulation.keep_from``), and reads of
the session's rows (:func:`session_blocks`) reach back through the library.

If the disk is slower than the data, the writer's queue fills to ``runlib_queue_bytes``; the
following checkpoints are refused (never waited for) and their rows stay in memory, where
the window stretches up to the session's row limit (three windows) and the session pauses
saying so. A run's last rows, when it is archived, are taken while the queue holds less than
twice its bound; beyond that (a disk stuck for long) they are lost and recorded (``lost_rows``,
``lost_ranges``).

If the disk refuses the writes (full, I/O error: the writer's ``failure``), the writer keeps
them and tries again; the session's ``reason`` says recording stopped and why
(:meth:`SessionRecorder.problem`, prefix :data:`RECORDING`), the queued rows (up to
``runlib_queue_bytes``) are written when the disk takes them again, in the same run. Rows past
that budget are lost: the run records their exact step range (``lost_ranges``) and goes on.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from server.jobs.heavy import offloaded
from server.jobs.libfiles import verify_span
from server.sessions.errors import BudgetExceededError, RowsMissingError
from server.settings import Settings
from server.workers import holds
from sim_core.controllers import CONTROLLERS
from sim_core.engine import budget as B
from sim_core.engine import layout as Lo
from sim_core.runlib import CheckpointWriter, RunLibrary, UnknownRunError
from sim_core.runlib.damage import guarded
from sim_core.runlib.losses import lost_within, merged
from sim_core.runlib.store import new_run_id

if TYPE_CHECKING:
    from server.sessions.session import Session


def run_name(preset: str | None, controller: str, created: float) -> str:
    """A run's name in the library: its preset, its controller's title and when it began (UTC),
    e.g. ``exp2-stw · Super-twisting (STW) · 2026-12-25 05:40 UTC``."""
    info = CONTROLLERS.get(controller)
    title = info.title if info is not None else controller
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(created))
    return " · ".join(part for part in (preset, title, when) if part)


def checkpoint_due(
    now: float, k: float, last: float, interval: float, saved: float, half: float, backoff: float
) -> bool:
    """The checkpoint rule: due every ``interval`` s of wall clock since ``last``, or sooner
    once ``half`` a window of rows waits (steps ``saved..k``) and the queue's back-off (until
    ``backoff``, s) is over."""
    return now - last >= interval or (k - saved >= half and now >= backoff)


FLUSH_TIMEOUT = 60.0  # s a reader waits for the writer before reading rows that left memory
RECORDING = "recording "  # how a session's reason about its recording begins ("recording stopped: ...")
STATES_IN_MEMORY = 1024  # a run's newest state records kept in memory for forks (older: in the library)


HAND_OVER = {"action": "hand over"}
"""The ``changes`` of the control event that ends a run a lab process handed over as it stopped
(:meth:`SessionRecorder.hand_over`), at its last step."""


class RunStore:
    """The server's run library and its writer thread (one per server process)."""

    def __init__(self, settings: Settings) -> None:
        path = Path(settings.runlib_path) if settings.runlib_path else None
        self.library = RunLibrary(path, max_bytes=int(settings.runlib_max_bytes))
        # runs a crashed server left recording (in a lab of several processes, those of this one's sessions)
        self.recovered = self.library.recover(mine=lambda session: holds(settings, session))
        self.writer = CheckpointWriter(
            self.library, int(settings.runlib_queue_bytes), retry_interval=settings.runlib_retry
        )
        self.interval = settings.runlib_checkpoint

    def health(self) -> dict[str, Any]:
        """The library's part of ``GET /api/health``: ``runlib`` ``ok`` or ``degraded`` (its
        writes fail now), with the error, since when (Unix s) and the bytes of rows held for it."""
        failure = self.writer.failure
        if failure is None:
            return {"runlib": "ok"}
        return {
            "runlib": "degraded",
            "runlib_error": failure.error,
            "runlib_failing_since": failure.since,
            "runlib_held_bytes": self.writer.queued_bytes,
        }

    def recorder(self, session: Session) -> SessionRecorder:
        """A recorder for ``session``'s runs."""
        return SessionRecorder(self, session)

    def flush(self, timeout: float = FLUSH_TIMEOUT) -> bool:
        """Wait (off the event loop) until everything handed over so far is written."""
        return self.writer.flush(timeout)

    def close(self) -> None:
        """Write what is queued, stop the writer, close the library."""
        self.writer.close()
        self.library.close()


class SessionRecorder:
    """Records one session's current run; every method is called under the session's lock."""

    def __init__(self, store: RunStore, session: Session) -> None:
        self.store = store
        self.session = session
        self._last = -math.inf
        self._backoff_until = -math.inf  # no early checkpoint before this wall time (the queue was full)
        self.started()

    def started(self) -> None:
        """The session's log restarted (reset, new simulation): the next checkpoint begins a new run."""
        self.run_id: str | None = None
        self.saved = self.session.sim.log_start  # rows of steps < saved are handed to the writer
        self.events_saved = 0
        self.lost_ranges: list[list[int]] = []  # [first, stop) steps of this run given up past the writer's budget
        self.archived = False
        self.handed_over: tuple[str, int] | None = None  # (run, step) of the last hand-over
        self._members_saved: frozenset[str] = frozenset()  # the session's members the run's record holds
        self._key_saved: str | None = None  # the session's share key the run's record holds
        # (step, record) of the run's newest states handed over, oldest first (sim_core/engine/snapshot.py);
        # the previous run's, kept for a fork of it (continue_fork)
        self._previous_states: deque[tuple[int, bytes]] = getattr(self, "states", deque())
        self.states: deque[tuple[int, bytes]] = deque(maxlen=STATES_IN_MEMORY)

    def resume(self, run_id: str, events_saved: int) -> None:
        """Go on recording the library's run ``run_id`` (reopened: ``server/runs/restore.py``), which
        holds the session's rows up to its step and its first ``events_saved`` events."""
        self.started()
        self.run_id = run_id
        self.saved = self.session.sim.k
        self.events_saved = events_saved
        self._members_saved, self._key_saved = self.session.members, self.session.share_key  # (restored from it)

    def checkpoint(self, now: float, force: bool = False, final: bool = False) -> bool:
        """Hand the rows and events since the last checkpoint to the writer: every
        ``runlib_checkpoint`` s of wall clock, sooner once half a window of rows waits (so a
        fast run in a small window never fills its memory), or now if ``force``; never waits.
        False when it was not due (nothing changed: :meth:`schedule` is the same)."""
        sim = self.session.sim
        if self.archived or not (force or checkpoint_due(now, sim.k, *self.schedule())):
            return False
        self._last = now
        session, writer = self.session, self.store.writer
        run_id = self.run_id
        if run_id is None:
            if sim.k == 0:
                return True
            run_id = self._begin(first_step=self.saved)
        events = session.run_events[self.events_saved :]
        if not force and sim.k == self.saved and not events and not self._access_changed():
            return True  # nothing new since the last checkpoint
        rows = sim.log_rows(self.saved, sim.k)
        if rows.shape[0]:
            if writer.submit_rows(run_id, self.saved, rows, final=final):
                self.saved = sim.k
            elif writer.failure is not None and not final:  # the disk refuses and the budget is full: lost
                self._lose(run_id, sim.k)
            elif not final:  # the writer's queue is full: queue nothing more, try again after an interval
                self._backoff_until = now + self.store.interval
                return True
        writer.add_events(run_id, events)
        self.events_saved += len(events)
        if self.saved == sim.k:  # the rows before the state and its events go first
            self._save_state(run_id)
        members = session.members if session.members != self._members_saved else None  # only when they change
        writer.submit("update_run", run_id, metrics=session.metrics.to_json(), owner=session.owner, members=members)
        self._members_saved = session.members
        self._save_key(run_id)
        return True

    def _lose(self, run_id: str, stop_step: int) -> None:
        """Give up the rows of steps ``saved..stop_step-1`` (the writer's budget is full while the
        disk refuses the writes): the run records their range (``RunLibrary.lose_rows``)."""
        if self.lost_ranges and self.lost_ranges[-1][1] == self.saved:
            self.lost_ranges[-1][1] = stop_step
        else:
            self.lost_ranges.append([self.saved, stop_step])
        self.store.writer.submit("lose_rows", run_id, stop_step)
        self.saved = stop_step

    def problem(self) -> str | None:
        """What the session's ``reason`` says of its recording (None: all is well): the library's
        writes failing now, the rows held for it, the steps lost; each begins with :data:`RECORDING`."""
        failure, lost = self.store.writer.failure, self.lost_ranges
        if failure is None and not lost:
            return None
        dt = self.session.sim.dt
        gone = ", ".join(f"{a}-{b - 1} (t = {a * dt:g}-{(b - 1) * dt:g} s)" for a, b in lost[-3:])
        gone = f"{len(lost)} ranges, the last {gone}" if len(lost) > 3 else gone
        if failure is None:
            return f"{RECORDING}lost steps {gone} while the run library's writes failed; the run goes on"
        when = time.strftime("%H:%M:%S UTC", time.gmtime(failure.since))
        budget = B.human(self.store.writer.max_queue_bytes)
        text = (
            f"{RECORDING}stopped: the run library cannot write ({failure.error}) since {when}; the rows are held in "
            f"memory up to {budget} (IWIP_RUNLIB_QUEUE_BYTES) and written when it works again"
        )
        return f"{text}; lost past that budget: steps {gone}" if lost else text

    def _save_state(self, run_id: str) -> None:
        """Queue the run's full state now (its last stored step), with the running metrics when
        they hold every row since the reset; a run without one (diverged, C backend) has none."""
        sim, metrics = self.session.sim, self.session.metrics
        state = sim.capture_state({"metrics": metrics.state} if metrics.n == sim.k else None)
        if state is None:
            return
        record = state.encode()
        if self.states and self.states[-1][0] == state.step:
            self.states.pop()  # (a paused run's later changes: the newer state holds them too)
        self.states.append((state.step, record))
        if self.store.writer.failure is None:  # (not piled up while the disk refuses: the next one will do)
            self.store.writer.submit("add_state", run_id, state.step, state.events, record)

    def state_records(self, step: int) -> list[bytes]:
        """The records of the states kept in memory at steps <= ``step``, newest first."""
        return [record for at, record in reversed(self.states) if at <= step]

    def _access_changed(self) -> bool:
        """Has the session's members or share key changed since the run's record took them?"""
        return self.session.members != self._members_saved or self.session.share_key != self._key_saved

    def _save_key(self, run_id: str) -> None:
        """Queue the session's share key for the run's record if it changed (made, revoked)."""
        key = self.session.share_key
        if key != self._key_saved:
            self.store.writer.submit("set_share_key", run_id, key)
            self._key_saved = key

    def save_access(self) -> None:
        """The session's members or share key changed (``server/auth/privacy.py``): queue them for
        the run's record now rather than at the next checkpoint (never waits), so a crash right
        after a revoke does not give the key back. Nothing before the run's first checkpoint:
        that one begins the run with them."""
        if self.archived or self.run_id is None or not self._access_changed():
            return
        members = self.session.members if self.session.members != self._members_saved else None
        if members is not None:
            self.store.writer.submit("update_run", self.run_id, members=members)
            self._members_saved = members
        self._save_key(self.run_id)

    def schedule(self) -> tuple[float, float, int, int, float]:
        """The checkpoint rule's numbers (:func:`checkpoint_due`): the last
        checkpoint (wall s), the interval (s), the first step not handed over, half a window
        (rows) and the back-off's end (wall s)."""
        half_window = (self.session.sim.window_rows or 2**62) // 2
        return self._last, self.store.interval, self.saved, half_window, self._backoff_until

    def _begin(self, first_step: int) -> str:
        """Queue the start of the session's current run in the library, its rows from ``first_step``; its id."""
        session, sim = self.session, self.session.sim
        run_id = self.run_id = new_run_id()
        self.store.writer.begin_run(
            run_id,
            dt=sim.dt,
            config=sim.reset_config,
            preset=sim.preset,
            reading=sim.reading,
            controller=str(sim.reset_config["controller.name"]),
            name=run_name(sim.preset, str(sim.reset_config["controller.name"]), time.time()),
            session=session.id,
            owner=session.owner,
            share_key=session.share_key,
            first_step=first_step,
        )
        self._key_saved = session.share_key
        return run_id

    def continue_fork(self, parent_run: str | None) -> None:
        """The session's new run is a fork (``server/sessions/timeline.py``) whose log holds only its
        steps ``saved...``: the rows before are ``parent_run``'s, so begin the run now from step
        0 with those rows copied in the library, queued ahead of its checkpoints (never waits).
        Without a parent (nothing was stored) it begins at ``saved`` like a pruned run. The
        parent's states kept in memory before the fork's step are the fork's too (its steps
        and events up to there are the parent's): a later fork of the fork starts from them."""
        at = self.session.sim.k
        self.states.extend((step, record) for step, record in self._previous_states if step < at)
        if self.saved == 0:
            return  # every row is in memory: the first checkpoint stores them
        run_id = self._begin(first_step=0 if parent_run is not None else self.saved)
        if parent_run is not None:
            self.store.writer.submit("copy_rows", parent_run, run_id, self.saved)

    def hand_over(self) -> None:
        """Hand every row and event to the writer and leave the run recording for the next lab
        process (``server/runs/restore.py``), its events ending with :data:`HAND_OVER` at the
        session's step (the restored session says no row was lost if the library holds them all)."""
        self.checkpoint(self.session.clock(), force=True, final=True)
        sim = self.session.sim
        if self.run_id is not None and not self.archived and self.handed_over != (self.run_id, sim.k):
            self.handed_over = (self.run_id, sim.k)  # a second stop at the same step adds nothing
            event = {"step": sim.k, "t": sim.t, "kind": "control", "changes": dict(HAND_OVER)}
            self.store.writer.add_events(self.run_id, [event])

    def archive(self, reason: str) -> str | None:
        """Finish the current run with ``reason`` (see :data:`sim_core.runlib.REASONS`) and
        return its id (None: nothing to store, or already archived)."""
        sim = self.session.sim
        if self.archived or (self.run_id is None and sim.k == 0):
            return None
        self.checkpoint(self.session.clock(), force=True, final=True)
        run_id = self.run_id
        assert run_id is not None
        writer = self.store.writer
        if sim.k > self.saved:  # refused: the writer's queue is full; the run records which rows
            self._lose(run_id, sim.k)
        writer.submit(
            "finish_run",
            run_id,
            reason=reason,
            metrics=self.session.metrics.to_json(),
            replay=sim.replay_document(),
        )
        self.archived = True
        return run_id

    def keep_from(self) -> int:
        """Rows of steps >= this must stay in memory: not yet handed to the writer or not yet streamed."""
        return min(self.saved, self.session.rows_sent)


def session_blocks(
    session: Session, first_step: int = 0, stop_step: int | None = None, columns: Sequence[str] | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """``(first_step, rows)`` blocks of the session's run since its last reset, steps
    ``first_step..stop_step-1``, from the library for the rows that left memory and from the
    in-memory log for the rest (a snapshot taken by this call: the run may go on or be reset
    meanwhile). Rows the library pruned (``runlib_max_bytes``) or lost are skipped. Iterate off
    the event loop: it may wait for the writer."""
    names = list(Lo.COLUMNS if columns is None else columns)
    ids = [Lo.L[c] for c in names]
    with session.lock:
        sim = session.sim
        start, k = sim.log_start, sim.k
        memory = sim.log
        rec = session.recorder
        run_id = rec.run_id if rec is not None else None
    stop = k if stop_step is None else min(stop_step, k)
    a = max(0, first_step)

    def blocks() -> Iterator[tuple[int, np.ndarray]]:
        if a < start and run_id is not None and rec is not None:
            rec.store.flush()
            yield from guarded(run_id, rec.store.library.iter_rows(run_id, a, min(stop, start), names))
        chunk = 4096
        for s in range(max(a, start), stop, chunk):
            part = memory[s - start : min(stop, s + chunk) - start]
            yield s, part if columns is None else part[:, ids]

    return blocks()


def lost_rows_error(
    lost_ranges: Sequence[Sequence[int]], first_step: int, stop_step: int, dt: float
) -> RowsMissingError | None:
    """The 410 of an export of steps ``first_step..stop_step-1`` of a run that lost some of them
    (``lost_ranges``: its ``[first, stop)`` pairs); None when it lost none of them."""
    lost = lost_within(merged(lost_ranges), first_step, stop_step)
    if not lost:
        return None
    n = sum(b - a for a, b in lost)
    why = (
        f"{n} rows of them were lost ({len(lost)} ranges) while its disk refused the writes past the budget of "
        "rows held in memory (IWIP_RUNLIB_QUEUE_BYTES); ?lost=skip exports the rows it has"
    )
    return RowsMissingError(lost[0][0], lost[-1][1], dt, gone=True, why=why)


def missing_rows(session: Session, first_step: int, stop_step: int, skip_lost: bool = False) -> RowsMissingError | None:
    """The error of an export of the session's steps ``first_step..stop_step-1`` whose rows older
    than its window the library does not have (lost: 410, unless ``skip_lost``; not written yet,
    its writes failing: 409), None when it has them (or the session keeps every row). Call off
    the event loop: it may wait for the writer."""
    with session.lock:
        sim, rec = session.sim, session.recorder
        if rec is None:
            return None
        stop = min(stop_step, sim.k, sim.log_start)
        run_id, dt, lost = rec.run_id, sim.dt, [list(r) for r in rec.lost_ranges]
    if first_step >= stop:
        return None
    rec.store.flush()
    stored = 0
    if run_id is not None:
        try:
            info = rec.store.library.get_run(run_id)
            stored, lost = int(info["steps"]), lost + info["lost_ranges"]
        except UnknownRunError:  # (its beginning is not written yet)
            pass
    error = None if skip_lost else lost_rows_error(lost, first_step, stop, dt)
    if error is not None or stored >= stop:
        return error
    failure = rec.store.writer.failure
    why = (
        f"its writes fail ({failure.error}); the rows are held in memory and written when it works again "
        "(GET /api/health: runlib ok)"
        if failure is not None
        else "its writer is behind; try again"
    )
    return RowsMissingError(max(first_step, stored), stop, dt, gone=False, why=why)


def refuse_lost(info: dict[str, Any], first_step: int, stop_step: int, lost: str = "refuse") -> None:
    """Raise the 410 of :func:`lost_rows_error` when the stored run ``info`` (its RunInfo) lost
    rows of steps ``first_step..stop_step-1``, unless ``lost`` is skip (the rows it has answered)."""
    error = lost_rows_error(info["lost_ranges"], first_step, stop_step, float(info["dt"]))
    if error is not None and lost != "skip":
        raise error


def refuse_missing(session: Session, first_step: int, stop_step: int, lost: str = "refuse") -> None:
    """Raise :func:`missing_rows`' 410 or 409 for the session's steps ``first_step..stop_step-1``
    (``lost`` skip: lost rows are left out, not refused). Off the event loop."""
    error = missing_rows(session, first_step, stop_step, skip_lost=lost == "skip")
    if error is not None:
        raise error


def verify_session_rows(session: Session, first_step: int, stop_step: int) -> None:
    """Decode the rows of steps ``first_step..stop_step-1`` that only the library holds, in the
    worker process (``server/jobs/libfiles.py``; a damaged run raises ``DamagedRunError``, 409)
    before a streamed answer's first byte. Off the event loop."""
    with session.lock:
        start = session.sim.log_start
        rec = session.recorder
        run_id = rec.run_id if rec is not None else None
    if rec is not None and run_id is not None and first_step < start:
        rec.store.flush()  # (the worker reads the library file: every row handed over written)
        offloaded(verify_span, str(rec.store.library.path), run_id, first_step, min(stop_step, start))


def contiguous_tail(blocks: Iterable[tuple[int, np.ndarray]], stop: int) -> np.ndarray:
    """The rows of ``(first_step, rows)`` blocks (in order) that run without a gap up to step
    ``stop`` - 1, joined (rows x ``layout.COLUMNS``; none when step ``stop - 1`` is missing)."""
    parts = list(blocks)
    kept: list[np.ndarray] = []
    end = stop
    for first, rows in reversed(parts):
        if first + rows.shape[0] != end:
            break
        kept.insert(0, rows)
        end = first
    return np.concatenate(kept) if kept else np.empty((0, Lo.N_L))


def whole_run(session: Session, max_bytes: int) -> tuple[np.ndarray, float]:
    """(every row of the session's run since its last reset, dt in s): a view of the in-memory
    log when it holds them all, else those rows joined with the older ones from the library
    (rows it pruned are missing: the first row's ``t`` says where the rows start). Raises
    :class:`BudgetExceededError` (409) when they would take more than ``max_bytes`` in memory.
    Call off the event loop: it may wait for the writer."""
    with session.lock:
        sim = session.sim
        if sim.log_start == 0:
            return sim.log, sim.dt
        k, dt = sim.k, sim.dt
        if B.log_bytes(k) > max_bytes:
            raise BudgetExceededError(
                f"the run holds {B.describe(k)}, more than the {B.human(max_bytes)} of the session's log "
                "budget that judging it in memory may take; reset and run the step's scenario again",
                {"rows": k, "bytes": B.log_bytes(k), "budget": max_bytes},
            )
        blocks = session_blocks(session, 0, k)
    parts = [rows for _step, rows in blocks]
    return (np.concatenate(parts) if parts else np.empty((0, Lo.N_L))), dt


def steps_between(dt: float, t0: float | None, t1: float | None, k: int) -> tuple[int, int]:
    """A step range holding every row with t0 <= t <= t1 (s), one step wider on each side
    (the rows' own ``t`` decides: see :func:`trim_time`)."""
    a = 0 if t0 is None else max(0, math.floor(min(t0 / dt, k)) - 1)  # min: t0 = 1e308 is not an overflow
    b = k if t1 is None else min(k, math.ceil(min(t1 / dt, k)) + 2)
    return a, max(a, b)


def time_slice(rows: np.ndarray, t_col: int, t0: float | None, t1: float | None) -> tuple[int, int]:
    """(a, b): ``rows[a:b]`` are those with t0 <= t <= t1 (the CSV export's tolerance, 1e-12 s)."""
    if rows.shape[0] == 0 or (t0 is None and t1 is None):
        return 0, rows.shape[0]
    t = rows[:, t_col]
    a = 0 if t0 is None else int(np.searchsorted(t, t0 - 1e-12, side="left"))
    b = rows.shape[0] if t1 is None else int(np.searchsorted(t, t1 + 1e-12, side="right"))
    return a, max(a, b)


def session_time_blocks(session: Session, t0: float | None, t1: float | None) -> Iterator[np.ndarray]:
    """Every column of the session's rows with t0 <= t <= t1 s (either bound optional), block by
    block, reaching back through the library (:func:`session_blocks`)."""
    with session.lock:
        dt, k = session.sim.dt, session.sim.k
        a, b = steps_between(dt, t0, t1, k)
        source = session_blocks(session, a, b)

    def blocks() -> Iterator[np.ndarray]:
        for _step, rows in source:
            lo, hi = time_slice(rows, Lo.L_T, t0, t1)
            if hi > lo:
                yield rows[lo:hi]

    return blocks()


def info_public(info: dict[str, Any]) -> dict[str, Any]:
    """A run's description as the API gives it (no owner)."""
    return {k: v for k, v in info.items() if k not in ("owner", "pid")}
