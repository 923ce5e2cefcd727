"""Lockstep: two compiled calls per tick pace, step and finish every simply-running session.

A session whose tick needs nothing special (running on schedule, within its limits and its
share of the step budget, the compiled kernel, no imported changes waiting) is stepped here
with the others. The first nopython call, which releases the GIL, decides for each session
the steps it owes the wall clock (the pacer's rule, :func:`server.realtime.pacing.owed`), checks them
against its step budget and the log's room reserved, runs them
(:func:`sim_core.engine.kernel.run_steps`), folds the new rows into its running metrics
(:func:`server.sessions.live_metrics.fold_rows`) and passes them through its fallen detector
(:func:`server.sessions.fallen.scan_rows`): the functions and arrays of the per-session path, so the
numbers are the same bit for bit however a run's steps are split between the two (tested).
It also does a paused session's tick (no lag; the batch and checkpoint rules). The second
call, given the wall time after the first, finishes each stepped session without a fall, a
divergence or a re-sync due: it advances the step count, folds the cost estimate, stores the
lag and records the real-time factor, as :meth:`Session.finish_lockstep` does, and applies
the batch and checkpoint rules (``server/realtime/tickstate.py``), then sorts the outcomes: Python
visits only the sessions that need it (a checkpoint, the log's room: :meth:`Session.plan_room`,
``finish_lockstep`` or :meth:`Session.tick`), and the sessions with a batch due and nothing
else (or only a checkpoint, taken first) go to a third compiled call, which writes their
frames with no Python per session
(``server/streaming/frames.py``; the batches it refuses go by ``_flush``). On a tick with nothing due,
Python does nothing per session: the loop holds its worker's gate through the tick instead of
each session's lock, and the first call skips a session whose lock a thread holds or waits
for (its ``BUSY`` count: ``server/realtime/session_lock.py``). Each log the table points at is followed
by the prefaulter (``server/realtime/prefault.py``), which maps its pages ahead of the rows off the loop.

The calls find each session's arrays through a table of their addresses and sizes, one slot
per session of the worker (numba typed lists would do the same, but compile for about a second
in every process). The table holds no reference to a simulation's arrays: the first call
checks a slot, while no thread holds the session's lock, against the session's
``GENERATION`` (renewed when its simulation, metrics or detector is replaced) and then the
simulation's ``kernel_version`` (in its counters; renewed when one of its arrays is
replaced), and reads nothing else of a slot that is out of date (Python refills it and passes
it again). So a replaced log is freed at once, and rows the log's window shifts in place keep
their address; the table is rebuilt when a session comes or goes.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numba import carray, njit

from server.realtime import tickstate as T
from server.realtime.pacing import lag, owed, record
from server.realtime.pointers import f64 as _f64
from server.realtime.pointers import i64 as _i64
from server.realtime.pointers import u64 as _u64
from server.realtime.prefault import Prefaulter
from server.realtime.tickstate import checkpoint_due, flush_due
from server.sessions.fallen import scan_rows
from server.sessions.live_metrics import fold_rows
from server.streaming import frames
from server.streaming.frames import FrameWriter
from sim_core.engine import layout as Lo
from sim_core.engine.kernel import run_steps
from sim_core.engine.simulation import BASE, VERSION, K

if TYPE_CHECKING:
    from server.sessions.session import Session

log = logging.getLogger("iwip.server")

# a slot's columns in the tables: the kernel's arrays (sim_core.Simulation.kernel_arrays), the
# running metrics' and the fallen detector's state vectors, the simulation's counters (k, the
# log's first step), the pacer's state (server/realtime/pacing.py) and the session's (server/realtime/tickstate.py)
_P, _X, _C, _S, _RNG, _LOG, _METRICS, _FALLS, _COUNTERS, _PACE, _TICK = range(11)
_N_ARRAYS = 11
# a slot's numbers: settling band (rad), fallen angle (rad), hold (s), a step's cost weight, 1.0 if its
# arrays fit the call, and the session's GENERATION and the simulation's kernel_version it was filled at
_BAND, _ANGLE, _HOLD, _WEIGHT, _FIT, _GENERATION, _VERSION = range(7)
_N_SLOT = 7
FLIPS_WIDTH = 2048  # most steps a session takes in one call (more: its own tick), the fallen flips' buffer
# a slot's outcome (out[i, 0]): not in the call, take Session.tick, recheck the log's room,
# stepped (finish in Python), finished by the call, finished but for a batch or checkpoint due,
# refill the slot first (its arrays were replaced)
SKIP, OWN, ROOM, STEPPED, DONE, PUBLISH, REFRESH = range(7)
# go[i]: 1 when the call may use slot i (its session skipped all the same while its BUSY count is not 0), else 0
# the calls' numbers (params[...]): the tick's, set when they change: tick period (s), the tick's
# step budget (s, all running sessions'), re-sync threshold (s), heartbeat and stream period (s);
# and each tick's: now (s), after the first call (s), jitter (s), s per unit of step cost
_PERIOD, _BUDGET, _THRESHOLD, _HEARTBEAT, _STREAM, _NOW, _DONE_AT, _JITTER, _PER_WEIGHT = range(9)
_N_PARAMS = 9


@njit(cache=True, nogil=True, error_model="numpy")
def _dues(tick: Any, out: Any, i: int, now: float, k: int, flush: bool) -> None:
    """Slot ``i``'s outcome once its tick is done but for publishing: :data:`PUBLISH` when a
    batch (``flush``, its schedule moved on: ``out[i, 1]`` = 1) or a checkpoint (``out[i, 3]``
    = 1) is due at ``now`` with the run at step ``k``, else :data:`DONE`."""
    checkpoint = tick[T.RECORDED] != 0.0 and checkpoint_due(
        now, k, tick[T.CK_LAST], tick[T.CK_INTERVAL], tick[T.CK_SAVED], tick[T.CK_HALF], tick[T.CK_BACKOFF]
    )
    out[i, 0] = PUBLISH if flush or checkpoint else DONE
    out[i, 1] = 1 if flush else 0
    out[i, 3] = 1 if checkpoint else 0


@njit(cache=True, nogil=True, error_model="numpy")
def _advance_all(address: Any, size: Any, slot: Any, go: Any, params: Any, out: Any, flips: Any, total: Any) -> None:
    """For every slot ``i`` with ``go[i]`` whose session is paused: its tick (no lag, the publishing
    dues: :func:`_dues`); whose session simply runs: the steps its pacer owes
    at ``params[_NOW]`` (``out[i]``: outcome, steps, the kernel's status, fallen flips, their row
    positions in ``flips[i]``) run from its step into its log's reserved rows, then folded into
    its metrics and fallen states. ``total``: the steps' summed cost weights and a running
    session's step budget (s). A slot is used only while its session's ``GENERATION`` and its
    simulation's ``kernel_version`` are those it was filled at (else :data:`REFRESH`, nothing
    read), and rows are written only within a log's size: the bounds are checked here, not trusted."""
    now, tick_period, budget_all, threshold = params[_NOW], params[_PERIOD], params[_BUDGET], params[_THRESHOLD]
    heartbeat, stream_period = params[_HEARTBEAT], params[_STREAM]
    running = 0
    for i in range(address.shape[0]):  # (every slot's session state is there: filled with the table)
        running += carray(_f64(address[i, _TICK]), (size[i, _TICK],))[T.RUNNING] != 0.0
    budget = budget_all / max(running, 1)
    width = flips.shape[1]
    weight = 0.0
    for i in range(address.shape[0]):
        out[i, 0] = SKIP
        out[i, 1] = 0
        out[i, 2] = Lo.STATUS_OK
        out[i, 3] = 0
        if go[i] == 0:
            continue
        a = address[i]
        z = size[i]
        tick = carray(_f64(a[_TICK]), (z[_TICK],))
        if tick[T.BUSY] != 0.0:  # a thread holds or waits for its lock: this tick skips it
            continue
        out[i, 0] = REFRESH
        if tick[T.GENERATION] != slot[i, _GENERATION]:  # another simulation, metrics or detector
            continue
        counters = carray(_i64(a[_COUNTERS]), (z[_COUNTERS],))
        if counters[VERSION] != slot[i, _VERSION]:  # an array replaced (reset, parameters, a grown log)
            continue
        if tick[T.RUNNING] == 0.0:  # paused (or diverged): Session.tick would only publish
            tick[T.LAG] = 0.0
            k = counters[K]
            _dues(tick, out, i, now, k, flush_due(tick, now, k, tick_period, stream_period, heartbeat))
            continue
        out[i, 0] = OWN
        if slot[i, _FIT] == 0.0 or tick[T.ANCHOR_DUE] != 0.0 or tick[T.SCHEDULED] != 0.0:
            continue  # (not the compiled kernel, starting, imported changes waiting: Session.tick)
        cost = tick[T.COST]
        k = counters[K]
        n = owed(carray(_f64(a[_PACE]), (z[_PACE],)), now, k, threshold, tick_period)
        if math.isnan(cost) or n < 0:  # cost not measured yet, or behind schedule: Session.tick
            continue
        if n > 0:
            if n * cost > budget or n > width:
                continue
            if k + n > tick[T.ROOM_UNTIL]:  # past the room reserved: Session.plan_room
                out[i, 0] = ROOM
                out[i, 1] = n
                continue
            row0 = k - counters[BASE]
            if row0 < 0 or row0 + n > z[_LOG]:  # not the room reserved (the log changed since): no step
                continue
            log = carray(_f64(a[_LOG]), (z[_LOG], Lo.N_L))
            rows = log[row0 : row0 + n]
            p = carray(_f64(a[_P]), (z[_P],))
            x = carray(_f64(a[_X]), (z[_X],))
            c = carray(_f64(a[_C]), (z[_C],))
            s = carray(_f64(a[_S]), (z[_S],))
            rng = carray(_u64(a[_RNG]), (z[_RNG],))
            d, st = run_steps(p, x, c, s, rng, k, n, rows)
            out[i, 1] = d
            out[i, 2] = st
            new = rows[:d]
            fold_rows(carray(_f64(a[_METRICS]), (z[_METRICS],)), new, slot[i, _BAND])
            out[i, 3] = scan_rows(new, slot[i, _ANGLE], slot[i, _HOLD], carray(_f64(a[_FALLS]), (z[_FALLS],)), flips[i])
            weight += d * slot[i, _WEIGHT]
        out[i, 0] = STEPPED
    total[0] = weight
    total[1] = budget


@njit(cache=True, nogil=True, error_model="numpy")
def _sort_outcomes(out: Any, todo: Any) -> None:
    """The slots Python has to do something for, from their outcomes: ``todo[0, 1:]`` those of
    Python (refill, own tick, the log's room, finishing, a checkpoint), ``todo[1, 1:]`` those
    with only a batch due (the frames call), each row's count in its column 0."""
    n_python = n_batch = 0
    for i in range(out.shape[0]):
        outcome = out[i, 0]
        if outcome == DONE or outcome == SKIP:
            continue
        if outcome == PUBLISH and out[i, 1] != 0 and out[i, 3] == 0:
            n_batch += 1
            todo[1, n_batch] = i
        else:
            n_python += 1
            todo[0, n_python] = i
    todo[0, 0] = n_python
    todo[1, 0] = n_batch


@njit(cache=True, nogil=True, error_model="numpy")
def _finish_all(address: Any, size: Any, slot: Any, go: Any, params: Any, out: Any, todo: Any) -> None:
    """For every slot ``i`` stepped by :func:`_advance_all` without a fall, a divergence or a
    re-sync due (``Session.finish_lockstep`` would only count and pace): the steps counted,
    the cost estimate folded (``Session.note_cost``), the lag and jitter stored and the
    real-time factor's record (``Session._paced``); its outcome becomes :data:`DONE`, or
    :data:`PUBLISH` when a batch (``out[i, 1]`` = 1: its schedule moved on) or a checkpoint
    (``out[i, 3]`` = 1) is due (``Session._publish``'s rules). ``params``: see :data:`_N_PARAMS`;
    ``todo``: every slot's outcome sorted for Python (:func:`_sort_outcomes`)."""
    done_at, jitter, per_weight = params[_DONE_AT], params[_JITTER], params[_PER_WEIGHT]
    now, tick_period, threshold = params[_NOW], params[_PERIOD], params[_THRESHOLD]
    heartbeat, stream_period = params[_HEARTBEAT], params[_STREAM]
    for i in range(address.shape[0]):
        if out[i, 0] != STEPPED or out[i, 2] != Lo.STATUS_OK or out[i, 3] != 0:
            continue
        a = address[i]
        z = size[i]
        tick = carray(_f64(a[_TICK]), (z[_TICK],))
        counters = carray(_i64(a[_COUNTERS]), (z[_COUNTERS],))
        pace = carray(_f64(a[_PACE]), (z[_PACE],))
        done = out[i, 1]
        k = counters[K] + done
        behind = lag(pace, done_at, k)
        if behind > threshold:  # cannot keep up: the re-sync is an event (Session._paced)
            continue
        counters[K] = k
        if done:
            tick[T.COST] = 0.7 * tick[T.COST] + 0.3 * (per_weight * slot[i, _WEIGHT])
        tick[T.LAG] = behind
        tick[T.JITTER] = jitter
        record(pace, done_at, k)
        _dues(tick, out, i, now, k, flush_due(tick, now, k, tick_period, stream_period, heartbeat))
    _sort_outcomes(out, todo)


def warm() -> None:
    """Compile the calls, or load them from numba's cache, before the first tick needs them."""
    none = np.zeros((0, _N_ARRAYS), dtype=np.int64)
    slot, go, out = np.zeros((0, _N_SLOT)), np.zeros(0, dtype=np.int64), np.zeros((0, 4), dtype=np.int64)
    _advance_all(none, none, slot, go, np.zeros(_N_PARAMS), out, np.zeros((0, 1), dtype=np.int64), np.zeros(2))
    _finish_all(none, none, slot, go, np.zeros(_N_PARAMS), out, np.zeros((2, 1), dtype=np.int64))
    frames.warm()  # (the third call's)


def _fits(arrays: tuple[np.ndarray, ...]) -> bool:
    """True when every array is what the calls read: C-ordered, writable, float64 (the noise
    state uint64, the counters int64), the log ``rows x layout.N_L``."""
    for j, a in enumerate(arrays):
        want = np.uint64 if j == _RNG else np.int64 if j == _COUNTERS else np.float64
        if a.dtype != want or not a.flags.c_contiguous or not a.flags.writeable or a.size == 0:
            return False
    return arrays[_LOG].ndim == 2 and arrays[_LOG].shape[1] == Lo.N_L and arrays[_COUNTERS].shape[0] > VERSION


Failed = Callable[["Session", Exception], None]


class Lockstep:
    """The table of every session's arrays and the per-tick calls (module docstring)."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter, prefaulter: Prefaulter | None = None) -> None:
        """``clock``: s, times the calls; ``prefaulter``: who maps the logs' pages ahead of their
        rows (``server/realtime/prefault.py``; None: nobody)."""
        self._clock = clock  # s: times the call for the sessions' stepping cost estimates
        self._prefault = prefaulter
        self._frames = FrameWriter((_P, _LOG, _METRICS, _COUNTERS, _PACE, _TICK))
        self._rebuild([])

    def _rebuild(self, sessions: list[Session]) -> None:
        self._members = list(sessions)
        size = len(self._members)
        self._frames.resize(size)
        self._address = np.zeros((size, _N_ARRAYS), dtype=np.int64)
        self._size = np.zeros((size, _N_ARRAYS), dtype=np.int64)
        self._slot = np.zeros((size, _N_SLOT))
        self._slot[:, _GENERATION] = -1.0  # not filled yet: refreshed before its first use
        for i, session in enumerate(sessions):  # the session's own state: never replaced
            self._address[i, _TICK] = session.tick_state.ctypes.data
            self._size[i, _TICK] = session.tick_state.shape[0]
        self._go = np.zeros(size, dtype=np.int64)
        self._out = np.zeros((size, 4), dtype=np.int64)
        self._todo = np.zeros((2, size + 1), dtype=np.int64)  # (_sort_outcomes)
        self._go_all = False  # True while _go holds 1 for every slot
        self._flips = np.empty((size, FLIPS_WIDTH), dtype=np.int64)
        self._params, self._total = np.zeros(_N_PARAMS), np.zeros(2)
        self._tick_numbers: tuple[float, ...] = ()  # what params holds of the tick's numbers

    def _refresh(self, i: int, session: Session) -> None:
        """While no thread holds the session's lock: point slot ``i`` at ``session``'s current
        arrays (marked unfit when they do not fit the call or the run has a C backend)."""
        generation = session.tick_state.item(T.GENERATION)  # (read first: a later change is seen)
        sim, metrics, fallen = session.sim, session.metrics, session.fallen
        version = sim.kernel_version
        session._mirror_recorder()
        arrays = (
            *sim.kernel_arrays(),
            metrics.state,
            fallen.state,
            sim.counters,
            session.pacer.state,
            session.tick_state,
        )
        ok = sim.compiled and _fits(arrays)
        if ok:
            self._address[i] = [a.ctypes.data for a in arrays]
            self._size[i] = [a.shape[0] for a in arrays]
            if self._prefault is not None:  # (its pages mapped ahead)
                self._prefault.follow(id(session), arrays[_LOG], sim.counters, sim.dt)
        else:  # only the session's state and the counters (the version is read from them)
            self._address[i] = self._size[i] = 0
            for j in (_COUNTERS, _TICK):
                self._address[i, j], self._size[i, j] = arrays[j].ctypes.data, arrays[j].shape[0]
        self._slot[i] = (
            metrics.band,
            fallen.angle,
            fallen.hold,
            arrays[_P][Lo.P_SUBSTEPS] + 1.0 if ok else 0.0,  # a step's relative cost (RK4 substeps + the rest)
            1.0 if ok else 0.0,
            generation,
            version,
        )

    def tick(
        self,
        sessions: list[Session],
        *,
        now: float,
        tick_period: float,
        jitter: float,
        step_budget: float,
        threshold: float,
        heartbeat: float,
        stream_period: float,
        failed: Failed,
    ) -> None:
        """One loop pass over the worker's ``sessions`` (in order) at wall time ``now``: each
        whose lock no thread holds or waits for is ticked, through the calls or by itself
        (:meth:`Session.tick`; the caller holds the sessions' gate: ``server/realtime/session_lock.py``),
        with ``step_budget`` (s of a tick) shared by the running ones; ``threshold``: the
        re-sync threshold (s), ``heartbeat``: s between batches while nothing changes,
        ``stream_period``: s between batches with news;
        ``failed(session, exc)`` for a session that raised (the others go on)."""
        if sessions != self._members:
            self._rebuild(sessions)
        if not sessions:
            return
        tick = _Tick(now, tick_period, jitter, step_budget * tick_period, threshold, heartbeat, stream_period, failed)
        if not self._go_all:
            self._go[:] = 1
            self._go_all = True
        own, budget = self._pass(tick)
        for i in own:
            try:
                sessions[i].tick(budget, jitter, tick_period)
            except Exception as exc:
                failed(sessions[i], exc)

    def _pass(self, tick: _Tick, again: bool = True) -> tuple[list[int], float]:
        """The two calls for the slots ``self._go`` (those not busy), then Python for
        the sessions they left and the frames call for the batches due; returns the slots that
        take their own tick and a running session's step budget (s). Slots to refill are
        refilled and passed once more (``again``)."""
        sessions = self._members
        params = self._params
        numbers = (tick.period, tick.budget_all, tick.threshold, tick.heartbeat, tick.stream)
        if numbers != self._tick_numbers:
            params[_PERIOD : _STREAM + 1] = numbers
            self._tick_numbers = numbers
        params[_NOW] = tick.now
        try:
            t0 = self._clock()
            _advance_all(self._address, self._size, self._slot, self._go, params, self._out, self._flips, self._total)
            elapsed = self._clock() - t0
        except Exception:  # raised before anything was stepped: every session takes its own tick
            log.exception("the lockstep call failed; its sessions tick on their own")
            return np.flatnonzero(self._go).tolist(), tick.budget_all / (sum(1 for s in sessions if s.running) or 1)
        weight, budget = self._total.tolist()
        per_weight = elapsed / weight if weight > 0 else 0.0
        done_at = self._clock()
        params[_DONE_AT] = done_at
        params[_JITTER] = tick.jitter
        params[_PER_WEIGHT] = per_weight
        todo = self._todo
        try:
            _finish_all(self._address, self._size, self._slot, self._go, params, self._out, todo)
        except Exception:  # the stepped sessions not finished yet are finished in Python
            log.exception("the lockstep's finishing call failed; its sessions finish in Python")
            _sort_outcomes(self._out, todo)
        out = self._out
        n_python, n_batch = todo[:, 0].tolist()
        own: list[int] = []
        refill: list[int] = []
        batch_too: list[int] = []  # (a checkpoint taken and a batch due: the frames call's as well)
        if n_python:
            python = todo[0, 1 : n_python + 1]
            # (what their frames' plans hold may change now; a checkpoint changes none of it)
            self._frames.forget(python[out[python, 0] != PUBLISH])
            for i, (outcome_i, steps, status, n_flips) in zip(python.tolist(), out[python].tolist(), strict=True):
                session = sessions[i]
                try:
                    if outcome_i == PUBLISH:  # (a checkpoint is due: n_flips; a batch too: steps)
                        session._checkpoint(tick.now, mirror=True)
                        if steps and session.sim.kernel_version == self._slot[i, _VERSION]:
                            batch_too.append(i)  # (its arrays the table's still)
                        elif steps:
                            session._flush(force=True)
                    elif outcome_i == STEPPED:
                        session.finish_lockstep(
                            tick.now,
                            done_at,
                            tick.jitter,
                            tick.period,
                            steps=steps,
                            status=status,
                            per_step=per_weight * float(self._slot[i, _WEIGHT]),
                            flips=self._flips[i, :n_flips].copy() if n_flips else _NO_FLIPS,
                        )
                    elif outcome_i == REFRESH and again:
                        self._refresh(i, session)
                        refill.append(i)
                    else:
                        if outcome_i == ROOM:
                            session.plan_room(steps)  # (False: at a limit, which its own tick handles)
                        own.append(i)
                except Exception as exc:
                    tick.failed(session, exc)
        if n_batch or batch_too:  # the frames call (server/streaming/frames.py), no Python per session
            due = todo[1, 1 : n_batch + 1]
            self._write_frames(np.append(due, np.asarray(batch_too, dtype=np.int64)) if batch_too else due, tick)
        if refill:  # (their new arrays, this tick)
            self._go_all = False
            self._go[:] = 0
            self._go[refill] = 1
            own.extend(self._pass(tick, again=False)[0])
        return own, budget

    def _write_frames(self, due: np.ndarray, tick: _Tick) -> None:
        """The due batches of the slots ``due`` in the third call (``server/streaming/frames.py``); those
        it leaves (or all, if it fails) by their own ``Session._flush``."""
        sessions = self._members
        try:
            left = self._frames.write(sessions, due, self._address, self._size)
        except Exception:  # (the call marks nothing sent unless it returns)
            log.exception("the frames call failed; its sessions flush on their own")
            left = due.tolist()
        for i in left:
            try:
                sessions[i]._flush(force=True)
            except Exception as exc:
                tick.failed(sessions[i], exc)


class _Tick(NamedTuple):
    """One loop pass's numbers (s): wall time, tick period, jitter, the step budget of all the
    running sessions, the re-sync threshold, the heartbeat, the stream's period; and who hears
    of a failed session. (A tuple: made every tick, at a tuple's cost.)"""

    now: float
    period: float
    jitter: float
    budget_all: float
    threshold: float
    heartbeat: float
    stream: float
    failed: Failed


_NO_FLIPS = np.zeros(0, dtype=np.int64)
