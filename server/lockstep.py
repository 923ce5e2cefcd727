"""Lockstep: one compiled call per tick steps every simply-running session of a worker.

A session whose tick needs nothing special (running on schedule, within its limits, the
compiled kernel, no imported changes waiting: :meth:`Session.plan_lockstep`) is stepped here
with the others. One nopython call, which releases the GIL, runs for each session its due
control steps (:func:`sim_core.kernel.run_steps`), folds the new rows into its running metrics
(:func:`server.live_metrics.fold_rows`) and passes them through its fallen detector
(:func:`server.fallen.scan_rows`): the functions and arrays of the per-session path, so the
numbers are the same bit for bit however a run's steps are split between the two (tested).

The call finds each session's arrays through a table of their addresses and sizes, one slot
per session of the worker (numba typed lists would do the same, but compile for about a second
in every process). The table holds no reference to the arrays: a slot is checked against the
session's current arrays (the simulation's ``kernel_version``, the metrics' and detector's
identity) right before the call that uses it, under the session's lock, while the session
keeps them alive. So a replaced log is freed at once, and rows the log's window shifts in place
keep their address; the table is rebuilt when a session comes or goes.
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

from sim_core import layout as Lo
from sim_core.kernel import run_steps

from .fallen import scan_rows
from .live_metrics import fold_rows

if TYPE_CHECKING:
    from .session import Session

# a slot's columns in the tables: the kernel's arrays (sim_core.Simulation.kernel_arrays), then
# the running metrics' and the fallen detector's state vectors
_P, _X, _C, _S, _RNG, _LOG, _METRICS, _FALLS = range(8)
_N_ARRAYS = 8
NO_ROOM = -1  # a slot's status when its log had not the rows planned: nothing stepped, tick on its own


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


@njit(cache=True, nogil=True, error_model="numpy")
def _advance_all(
    address: Any, size: Any, band: Any, angle: Any, hold: Any, k0: Any, row0: Any, n: Any, out: Any, flips: Any
) -> None:
    """For every slot ``i`` with ``n[i] > 0``: ``n[i]`` control steps from step ``k0[i]`` into
    its log's rows ``row0[i]...``, then those rows folded into its metrics and fallen states.
    ``address``/``size``: the slots' arrays (columns as ``_P``...); ``out[i]``: (steps done,
    the kernel's status or :data:`NO_ROOM`, fallen flips), their row positions in ``flips[i]``.
    Rows are written only within a log's size: the bounds are checked here, not trusted."""
    for i in range(address.shape[0]):
        out[i, 0] = 0
        out[i, 1] = Lo.STATUS_OK
        out[i, 2] = 0
        m = n[i]
        if m <= 0:
            continue
        a = address[i]
        z = size[i]
        if row0[i] < 0 or row0[i] + m > z[_LOG]:  # not the room planned (the log changed since): no step
            out[i, 1] = NO_ROOM
            continue
        log = carray(_f64(a[_LOG]), (z[_LOG], Lo.N_L))
        rows = log[row0[i] : row0[i] + m]
        p = carray(_f64(a[_P]), (z[_P],))
        x = carray(_f64(a[_X]), (z[_X],))
        c = carray(_f64(a[_C]), (z[_C],))
        s = carray(_f64(a[_S]), (z[_S],))
        rng = carray(_u64(a[_RNG]), (z[_RNG],))
        d, st = run_steps(p, x, c, s, rng, k0[i], m, rows)
        out[i, 0] = d
        out[i, 1] = st
        new = rows[:d]
        fold_rows(carray(_f64(a[_METRICS]), (z[_METRICS],)), new, band[i])
        out[i, 2] = scan_rows(new, angle[i], hold[i], carray(_f64(a[_FALLS]), (z[_FALLS],)), flips[i])


def warm() -> None:
    """Compile the call, or load it from numba's cache, before the first tick needs it."""
    none = np.zeros((0, _N_ARRAYS), dtype=np.int64)
    count, value = np.zeros(0, dtype=np.int64), np.zeros(0)
    _advance_all(none, none, value, value, value, count, count, count, np.zeros((0, 3), dtype=np.int64), none)


def _fits(arrays: tuple[np.ndarray, ...]) -> bool:
    """True when every array is what the call reads: C-ordered, writable, float64 (the noise
    state uint64), the log ``rows x layout.N_L``."""
    for j, a in enumerate(arrays):
        want = np.uint64 if j == _RNG else np.float64
        if a.dtype != want or not a.flags.c_contiguous or not a.flags.writeable or a.size == 0:
            return False
    return arrays[_LOG].ndim == 2 and arrays[_LOG].shape[1] == Lo.N_L


class Lockstep:
    """The table of every session's arrays and the per-tick call (module docstring)."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self._clock = clock  # s: times the call for the sessions' stepping cost estimates
        self._rebuild([])

    def _rebuild(self, sessions: list[Session]) -> None:
        self._members = list(sessions)
        self._slot = {id(s): i for i, s in enumerate(self._members)}
        size = len(self._members)
        self._stamp: list[tuple[Any, ...] | None] = [None] * size  # what slot i was last filled from
        self._ok = [False] * size  # slot i points at arrays that fit the call
        self._address = np.zeros((size, _N_ARRAYS), dtype=np.int64)
        self._size = np.zeros((size, _N_ARRAYS), dtype=np.int64)
        self._band, self._angle, self._hold, self._weights = (np.zeros(size) for _ in range(4))
        self._k0, self._row0, self._n = (np.zeros(size, dtype=np.int64) for _ in range(3))
        self._out = np.zeros((size, 3), dtype=np.int64)

    def _refresh(self, i: int, session: Session) -> bool:
        """Point slot ``i`` at ``session``'s current arrays; False if they do not fit the call."""
        sim, metrics, fallen = session.sim, session.metrics, session.fallen
        stamp = self._stamp[i]
        if (
            stamp is not None
            and stamp[0]() is sim
            and stamp[1] == sim.kernel_version
            and stamp[2]() is metrics
            and stamp[3]() is fallen
        ):
            return self._ok[i]  # no array replaced since (Simulation.kernel_version)
        self._stamp[i] = (weakref.ref(sim), sim.kernel_version, weakref.ref(metrics), weakref.ref(fallen))
        arrays = (*sim.kernel_arrays(), metrics.state, fallen.state)
        self._ok[i] = ok = _fits(arrays)
        if not ok:
            self._address[i] = 0
            self._size[i] = 0
            return False
        self._address[i] = [a.ctypes.data for a in arrays]
        self._size[i] = [a.shape[0] for a in arrays]
        self._band[i] = metrics.band
        self._angle[i] = fallen.angle
        self._hold[i] = fallen.hold
        self._weights[i] = arrays[_P][Lo.P_SUBSTEPS] + 1.0  # a step's relative cost (RK4 substeps + the rest)
        return True

    def run(self, sessions: list[Session], plans: Sequence[tuple[Session, int]]) -> list[tuple[int, int, float, Any]]:
        """Step the planned sessions (``(session, steps)``, each under its lock, its log's room
        reserved) in one compiled call; ``sessions`` are the worker's, in order. Returns per
        plan (steps done, the kernel's status, the estimated wall time per step in s, fallen
        flips' row positions). A plan whose arrays do not fit the call gets ``(-1, 0, 0.0,
        None)``: nothing was stepped, take the per-session path."""
        if sessions != self._members:
            self._rebuild(sessions)
        slot = self._slot
        index: list[int] = []
        steps: list[int] = []
        first: list[int] = []
        row: list[int] = []
        for session, n in plans:
            i = slot.get(id(session), -1)
            if i < 0 or not self._refresh(i, session):  # (checked now: the call uses the slot right after)
                index.append(-1)
                continue
            sim = session.sim
            index.append(i)
            steps.append(n)
            first.append(sim.k)
            row.append(sim.k - sim.log_start)
        chosen = [i for i in index if i >= 0]
        if not chosen:
            return [(-1, 0, 0.0, None)] * len(plans)
        self._n[:] = 0
        self._n[chosen] = steps
        self._k0[chosen] = first
        self._row0[chosen] = row
        flips = np.empty((len(self._members), max(steps, default=1)), dtype=np.int64)
        t0 = self._clock()
        _advance_all(
            self._address,
            self._size,
            self._band,
            self._angle,
            self._hold,
            self._k0,
            self._row0,
            self._n,
            self._out,
            flips,
        )
        elapsed = self._clock() - t0
        out = self._out.tolist()
        weights = self._weights.tolist()
        weight = sum(out[i][0] * weights[i] for i in chosen)
        per_weight = elapsed / weight if weight > 0 else 0.0
        results: list[tuple[int, int, float, Any]] = []
        for i in index:
            if i < 0:
                results.append((-1, 0, 0.0, None))
                continue
            done, status, n_flips = out[i]
            if status == NO_ROOM:
                results.append((-1, 0, 0.0, None))
                continue
            results.append((done, status, per_weight * weights[i], flips[i, :n_flips] if n_flips else _NO_FLIPS))
        return results


_NO_FLIPS = np.zeros(0, dtype=np.int64)
