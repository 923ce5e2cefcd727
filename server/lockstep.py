"""Lockstep: two compiled calls per tick pace, step and finish every simply-running session.

A session whose tick needs nothing special (running on schedule, within its limits and its
share of the step budget, the compiled kernel, no imported changes waiting) is stepped here
with the others. The first nopython call, which releases the GIL, decides for each session
the steps it owes the wall clock (the pacer's rule, :func:`server.pacing.owed`), checks them
against its step budget and the log's room reserved, runs them
(:func:`sim_core.kernel.run_steps`), folds the new rows into its running metrics
(:func:`server.live_metrics.fold_rows`) and passes them through its fallen detector
(:func:`server.fallen.scan_rows`): the functions and arrays of the per-session path, so the
numbers are the same bit for bit however a run's steps are split between the two (tested).
The second call, given the wall time after the first, finishes each session whose tick
needs nothing more (no batch or checkpoint due, no fall, no divergence, no re-sync): it
advances the step count, folds the cost estimate, stores the lag and records the real-time
factor, exactly as :meth:`Session.finish_lockstep` does. Python then only reads one flag per
session; the others are finished by ``finish_lockstep`` or take :meth:`Session.tick`.

The calls find each session's arrays through a table of their addresses and sizes, one slot
per session of the worker (numba typed lists would do the same, but compile for about a second
in every process). The table holds no reference to a simulation's arrays: a slot is checked
against the session's current ones (the simulation's ``kernel_version``, unique across
simulations, and the metrics' and detector's state vectors) right before the call that uses
it, under the session's lock, while the session keeps them alive. So a replaced log is freed
at once, and rows the log's window shifts in place keep their address; the table is rebuilt
when a session comes or goes.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

from sim_core import layout as Lo
from sim_core.kernel import run_steps

from . import pacing
from . import tickstate as T
from .fallen import scan_rows
from .live_metrics import fold_rows
from .pacing import lag, owed, record
from .tickstate import checkpoint_due

if TYPE_CHECKING:
    from .session import Session

log = logging.getLogger("iwip.server")

# a slot's columns in the tables: the kernel's arrays (sim_core.Simulation.kernel_arrays), the
# running metrics' and the fallen detector's state vectors, the simulation's counters (k, the
# log's first step), the pacer's state (server/pacing.py) and the session's (server/tickstate.py)
_P, _X, _C, _S, _RNG, _LOG, _METRICS, _FALLS, _COUNTERS, _PACE, _TICK = range(11)
_N_ARRAYS = 11
_BAND, _ANGLE, _HOLD, _WEIGHT = range(
    4
)  # a slot's numbers: settling band (rad), fallen angle (rad), hold (s), step cost
FLIPS_WIDTH = 2048  # most steps a session takes in one call (more: its own tick), the fallen flips' buffer
# a slot's outcome (out[i, 0]): not in the call, take Session.tick, recheck the log's room,
# stepped (finish in Python), finished by the call, finished but for a batch or checkpoint due
SKIP, OWN, ROOM, STEPPED, DONE, PUBLISH = range(6)
# go[i]: 0 not in the call, 1 in it, 2 in it with changes or events not yet sent (a batch is news)
_PARAMS1 = 4  # now (s), tick period (s), step budget (s), re-sync threshold (s)
_PARAMS2 = 8  # after the call (s), jitter (s), s per unit of step cost, now, tick period, threshold, heartbeat (s)


def _pointer(dtype: Any) -> Any:
    @intrinsic
    def to_pointer(typingctx: Any, address: Any) -> Any:
        sig = types.CPointer(dtype)(types.int64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(dtype)))

        return sig, codegen

    return to_pointer


_f64 = _pointer(types.float64)
_u64 = _pointer(types.uint64)
_i64 = _pointer(types.int64)


@njit(cache=True, nogil=True, error_model="numpy")
def _advance_all(address: Any, size: Any, slot: Any, go: Any, params: Any, out: Any, flips: Any, total: Any) -> None:
    """For every slot ``i`` with ``go[i]``: the steps its pacer owes at ``params[0]`` (``out[i]``:
    outcome, steps, the kernel's status, fallen flips, their row positions in ``flips[i]``)
    run from its step into its log's reserved rows, then folded into its metrics and fallen
    states; ``total[0]``: the steps' summed cost weights. Rows are written only within a log's
    size: the bounds are checked here, not trusted."""
    now, tick_period, budget, threshold = params[0], params[1], params[2], params[3]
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
        counters = carray(_i64(a[_COUNTERS]), (z[_COUNTERS],))
        cost = tick[T.COST]
        k = counters[0]
        n = owed(carray(_f64(a[_PACE]), (z[_PACE],)), now, k, threshold, tick_period)
        out[i, 0] = OWN
        if math.isnan(cost) or n < 0:  # cost not measured yet, or behind schedule: Session.tick
            continue
        if n > 0:
            if n * cost > budget or n > width:
                continue
            if k + n > tick[T.ROOM_UNTIL]:  # past the room reserved: Session.plan_room
                out[i, 0] = ROOM
                out[i, 1] = n
                continue
            row0 = k - counters[1]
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


@njit(cache=True, nogil=True, error_model="numpy")
def _finish_all(address: Any, size: Any, slot: Any, go: Any, params: Any, out: Any) -> None:
    """For every slot ``i`` stepped by :func:`_advance_all` without a fall, a divergence or a
    re-sync due (``Session.finish_lockstep`` would only count and pace): the steps counted,
    the cost estimate folded (``Session.note_cost``), the lag and jitter stored and the
    real-time factor's record (``Session._paced``); its outcome becomes :data:`DONE`, or
    :data:`PUBLISH` when a batch or (``out[i, 3]`` = 1) a checkpoint is due
    (``Session._publish``'s rules). ``params``: see :data:`_PARAMS2`."""
    done_at, jitter, per_weight = params[0], params[1], params[2]
    now, tick_period, threshold, heartbeat = params[3], params[4], params[5], params[6]
    for i in range(address.shape[0]):
        if out[i, 0] != STEPPED or out[i, 2] != Lo.STATUS_OK or out[i, 3] != 0:
            continue
        a = address[i]
        z = size[i]
        tick = carray(_f64(a[_TICK]), (z[_TICK],))
        counters = carray(_i64(a[_COUNTERS]), (z[_COUNTERS],))
        pace = carray(_f64(a[_PACE]), (z[_PACE],))
        done = out[i, 1]
        k = counters[0] + done
        behind = lag(pace, done_at, k)
        if behind > threshold:  # cannot keep up: the re-sync is an event (Session._paced)
            continue
        counters[0] = k
        if done:
            tick[T.COST] = 0.7 * tick[T.COST] + 0.3 * (per_weight * slot[i, _WEIGHT])
        tick[T.LAG] = behind
        tick[T.JITTER] = jitter
        record(pace, done_at, k)
        if go[i] == 2 or k > tick[T.PUBLISHED]:  # news: a batch on the stream's schedule
            flush = now >= tick[T.NEXT_FLUSH] - 0.5 * tick_period
        else:  # nothing new: a heartbeat
            flush = now - tick[T.LAST_FLUSH] >= heartbeat
        checkpoint = tick[T.RECORDED] != 0.0 and checkpoint_due(
            now, k, tick[T.CK_LAST], tick[T.CK_INTERVAL], tick[T.CK_SAVED], tick[T.CK_HALF], tick[T.CK_BACKOFF]
        )
        out[i, 0] = PUBLISH if flush or checkpoint else DONE
        out[i, 3] = 1 if checkpoint else 0


def warm() -> None:
    """Compile the calls, or load them from numba's cache, before the first tick needs them."""
    none = np.zeros((0, _N_ARRAYS), dtype=np.int64)
    slot, go, out = np.zeros((0, 4)), np.zeros(0, dtype=np.int64), np.zeros((0, 4), dtype=np.int64)
    _advance_all(none, none, slot, go, np.zeros(_PARAMS1), out, np.zeros((0, 1), dtype=np.int64), np.zeros(1))
    _finish_all(none, none, slot, go, np.zeros(_PARAMS2), out)
    pacing.warm()  # (and the pacer's and the checkpoint's rules, as the Python path calls them)
    checkpoint_due(0.0, 1, 0.0, 1.0, 0, 2**61, 0.0)
    checkpoint_due(0.0, 1, -math.inf, 1.0, 0, 2**61, -math.inf)


def _fits(arrays: tuple[np.ndarray, ...]) -> bool:
    """True when every array is what the calls read: C-ordered, writable, float64 (the noise
    state uint64, the counters int64), the log ``rows x layout.N_L``."""
    for j, a in enumerate(arrays):
        want = np.uint64 if j == _RNG else np.int64 if j == _COUNTERS else np.float64
        if a.dtype != want or not a.flags.c_contiguous or not a.flags.writeable or a.size == 0:
            return False
    return arrays[_LOG].ndim == 2 and arrays[_LOG].shape[1] == Lo.N_L and arrays[_COUNTERS].shape[0] >= 2


Failed = Callable[["Session", Exception], None]


class Lockstep:
    """The table of every session's arrays and the per-tick calls (module docstring)."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self._clock = clock  # s: times the call for the sessions' stepping cost estimates
        self._rebuild([])

    def _rebuild(self, sessions: list[Session]) -> None:
        self._members = list(sessions)
        size = len(self._members)
        self._stamp: list[tuple[Any, ...] | None] = [None] * size  # what slot i was last filled from
        self._ok = [False] * size  # slot i points at arrays that fit the call
        self._address = np.zeros((size, _N_ARRAYS), dtype=np.int64)
        self._size = np.zeros((size, _N_ARRAYS), dtype=np.int64)
        self._slot = np.zeros((size, 4))
        self._go = np.zeros(size, dtype=np.int64)
        self._out = np.zeros((size, 4), dtype=np.int64)
        self._flips = np.empty((size, FLIPS_WIDTH), dtype=np.int64)
        self._params1, self._params2, self._total = np.zeros(_PARAMS1), np.zeros(_PARAMS2), np.zeros(1)

    def _refresh(self, i: int, session: Session) -> bool:
        """Point slot ``i`` at ``session``'s current arrays; False if they do not fit the call
        (or the run has a C backend)."""
        sim, metrics, fallen = session.sim, session.metrics, session.fallen
        self._stamp[i] = (sim.kernel_version, metrics.state, fallen.state)  # (small vectors, not the log)
        session._mirror_recorder()
        arrays = (
            *sim.kernel_arrays(),
            metrics.state,
            fallen.state,
            sim.counters,
            session.pacer.state,
            session.tick_state,
        )
        self._ok[i] = ok = sim.compiled and _fits(arrays)
        if not ok:
            self._address[i] = 0
            self._size[i] = 0
            return False
        self._address[i] = [a.ctypes.data for a in arrays]
        self._size[i] = [a.shape[0] for a in arrays]
        self._slot[i] = (
            metrics.band,
            fallen.angle,
            fallen.hold,
            arrays[_P][Lo.P_SUBSTEPS] + 1.0,  # a step's relative cost (RK4 substeps + the rest)
        )
        return True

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
        failed: Failed,
    ) -> None:
        """One loop pass over the worker's ``sessions`` (in order) at wall time ``now``: each
        whose lock is free is ticked, through the calls or by itself (:meth:`Session.tick`),
        with ``step_budget`` (s of a tick) shared by the running ones; ``threshold``: the
        re-sync threshold (s), ``heartbeat``: s between batches while nothing changes;
        ``failed(session, exc)`` for a session that raised (the others go on)."""
        if sessions != self._members:
            self._rebuild(sessions)
        stamps, oks = self._stamp, self._ok
        go = [0] * len(sessions)
        held: list[Session] = []
        own: list[Session] = []
        active: list[int] = []
        running = 0
        try:
            for i, session in enumerate(sessions):
                if not session.running:
                    if session.lock.acquire(blocking=False):
                        held.append(session)
                        own.append(session)
                    continue
                running += 1
                if not session.lock.acquire(blocking=False):
                    continue  # a request holds it: this tick skips the session, as Session.tick does
                held.append(session)
                if session._needs_anchor or session._scheduled:
                    own.append(session)
                    continue
                sim = session.sim
                stamp = stamps[i]
                if (
                    stamp is None
                    or stamp[0] != sim.kernel_version
                    or stamp[1] is not session.metrics.state
                    or stamp[2] is not session.fallen.state
                ):
                    try:
                        ok = self._refresh(i, session)  # (checked now: the call uses the slot right after)
                    except Exception as exc:
                        failed(session, exc)
                        continue
                else:
                    ok = oks[i]
                if not ok:
                    own.append(session)
                    continue
                go[i] = 2 if session._dirty or len(session._events) != session._events_published else 1
                active.append(i)
            budget = step_budget * tick_period / (running or 1)
            if active:
                self._step(sessions, active, go, now, tick_period, jitter, budget, threshold, heartbeat, own, failed)
            for session in own:
                try:
                    session.tick(budget, jitter, tick_period)
                except Exception as exc:
                    failed(session, exc)
        finally:
            for session in held:
                session.lock.release()

    def _step(
        self,
        sessions: list[Session],
        active: list[int],
        go: list[int],
        now: float,
        tick_period: float,
        jitter: float,
        budget: float,
        threshold: float,
        heartbeat: float,
        own: list[Session],
        failed: Failed,
    ) -> None:
        """The two calls for the ``active`` slots, then Python for those the calls left (``own``
        gets those that take their own tick)."""
        self._go[:] = go
        p1 = self._params1
        p1[0], p1[1], p1[2], p1[3] = now, tick_period, budget, threshold
        try:
            t0 = self._clock()
            _advance_all(self._address, self._size, self._slot, self._go, p1, self._out, self._flips, self._total)
            elapsed = self._clock() - t0
        except Exception:  # raised before anything was stepped: every session takes its own tick
            log.exception("the lockstep call failed; its sessions tick on their own")
            own.extend(sessions[i] for i in active)
            return
        weight = float(self._total[0])
        per_weight = elapsed / weight if weight > 0 else 0.0
        done_at = self._clock()
        p2 = self._params2
        p2[0], p2[1], p2[2], p2[3], p2[4], p2[5], p2[6] = (
            done_at,
            jitter,
            per_weight,
            now,
            tick_period,
            threshold,
            heartbeat,
        )
        try:
            _finish_all(self._address, self._size, self._slot, self._go, p2, self._out)
        except Exception:  # the stepped sessions not finished yet are finished in Python
            log.exception("the lockstep's finishing call failed; its sessions finish in Python")
        out = self._out.tolist()
        for i in active:
            outcome, steps, status, n_flips = out[i]
            if outcome == DONE:
                continue
            session = sessions[i]
            try:
                if outcome == PUBLISH:
                    session._publish(now, tick_period, checkpoint=n_flips == 1)
                elif outcome == STEPPED:
                    session.finish_lockstep(
                        now,
                        done_at,
                        jitter,
                        tick_period,
                        steps=steps,
                        status=status,
                        per_step=per_weight * float(self._slot[i, _WEIGHT]),
                        flips=self._flips[i, :n_flips].copy() if n_flips else _NO_FLIPS,
                    )
                else:
                    if outcome == ROOM:
                        session.plan_room(steps)  # (False: at a limit, which its own tick handles)
                    own.append(session)
            except Exception as exc:
                failed(session, exc)


_NO_FLIPS = np.zeros(0, dtype=np.int64)
