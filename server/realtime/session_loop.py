"""A session's loop part: stepping what the wall clock says is due within the log's room, pacing, publishing, checkpoints.

The one tick path: the manager's loop calls :meth:`SessionLoop.tick` of every session each
tick; the steps run in the compiled kernel (``sim_core.engine.kernel``, through
``Simulation.step``), and the batch to the clients is the core's one writer
(:meth:`server.sessions.core.SessionCore.flush`).
"""

from __future__ import annotations

import math

from server.sessions.budget import limit_note, row_cap, time_limit
from server.sessions.core import SessionCore
from server.sessions.fallen import Transition
from server.sessions.notices import Diverged, FallChanged

HEARTBEAT = 0.5  # s between status-only batches while nothing changes


class SessionLoop:
    """The loop's side of a session (``core``): :meth:`tick`, the log's room, the cost
    estimate, pacing, the batch schedule and the run library's checkpoints."""

    def __init__(self, core: SessionCore) -> None:
        self.core = core
        self.cost: float | None = None  # estimated wall time per control step, s (None: not measured)
        self.needs_anchor = True  # the pacer is anchored at the next tick
        self.next_flush = -math.inf  # wall time the next batch is due, s
        self.last_flush = -math.inf  # wall time of the last batch, s
        self._limits_key: tuple[object, ...] | None = None  # what _limits was computed for
        self._limits: tuple[int, str, int | None] = (0, "bytes", None)  # row_cap's rows and limit, time_limit

    def restarted(self) -> None:
        """A new run: nothing measured, the pacer anchored at the next tick."""
        self.needs_anchor = True
        self.cost = None

    # ------------------------------------------------------------------ the log's room
    def room(self) -> tuple[int, str]:
        """(control steps the session may still take now, which limit bounds them): the log
        budget (rows in memory, ``server/sessions/budget.py``) and ``max_run_time`` if set."""
        core = self.core
        sim, settings = core.sim, core.settings
        windowed = core.recorder is not None
        key = (sim.dt, windowed, settings.session_log_budget, settings.log_window, settings.max_run_time)
        if key != self._limits_key:  # the same every tick but for a new dt or new settings
            self._limits_key = key
            self._limits = (*row_cap(settings, sim.dt, windowed), time_limit(settings, sim.dt))
        limit, which, by_time = self._limits
        sim.max_rows = limit
        core.keep_for_library()
        k = sim.k
        held = k - min(sim.keep_from, k) if windowed else k
        room = max(0, limit - held)
        if by_time is not None and by_time - k < room:
            room, which = max(0, by_time - k), "time"
        return room, which

    def cap_steps(self, n: int) -> int:
        """``n`` limited by :meth:`room`; pauses the session at the limit, saying which."""
        core = self.core
        room, which = self.room()
        if n > room and core.recorder is not None:  # hand the rows over first (never waits)
            core.recorder.checkpoint(core.clock(), force=True)
            room, which = self.room()
        if room == 0 and n > 0:
            core.running = False
            core.note = limit_note(core.settings, self._limits[0], which)
            core.dirty = True
        return min(n, room)

    def cap_time(self, n: int) -> int:
        """``n`` limited by ``max_run_time`` only (if set)."""
        by_time = time_limit(self.core.settings, self.core.sim.dt)
        return n if by_time is None else max(0, min(n, by_time - self.core.sim.k))

    # ------------------------------------------------------------------ stepping
    def advance(self, n: int, deadline: float) -> int:
        """Step up to ``n`` whole control steps, stopping early at wall time ``deadline``."""
        core = self.core
        clock = core.clock
        done = 0
        sim = core.sim
        while done < n and not sim.diverged:
            left = n - done
            if core.scheduled:  # an imported run's changes, each at its own step
                due = core.scheduled[0].step - sim.k
                if due <= 0:
                    self._apply_scheduled()
                    continue
                left = min(left, due)
            if self.cost is None:
                chunk = min(left, 16)
            else:
                room = deadline - clock()
                chunk = left if room == math.inf else max(1, min(left, int(room / self.cost)))
            t0 = clock()
            rows = sim.step(chunk)
            elapsed = clock() - t0
            m = rows.shape[0]
            if m:
                self.note_cost(max(elapsed / m, 1e-9))
                core.metrics.update(rows)
                self._announce_falls(core.fallen.update(rows, sim.k - m))
            done += m
            if m < chunk or clock() >= deadline:
                break
        if sim.diverged:
            self._diverged()
        return done

    def note_cost(self, per_step: float) -> None:
        """Fold a measured wall time per control step (s) into the stepping cost estimate."""
        cost = self.cost
        self.cost = per_step if cost is None else 0.7 * cost + 0.3 * per_step

    def _diverged(self) -> None:
        """The run just diverged: pause, say so, send the last rows, archive the run."""
        core = self.core
        sim = core.sim
        core.running = False
        core.dirty = True
        core.add_control_event({"state": "diverged", "reason": sim.diverged_reason})
        core.notify(Diverged(sim.diverged_reason, sim.diverged_t))
        core.flush(force=True)
        core.archive("diverged")

    def _apply_scheduled(self) -> None:
        core = self.core
        sim = core.sim
        while core.scheduled and core.scheduled[0].step <= sim.k:
            ev = core.scheduled.pop(0)
            sim.set(ev.changes, kind=ev.kind)
            core.add_event(sim.events[-1].to_json())
            core.dirty = True

    def _announce_falls(self, transitions: list[Transition]) -> None:
        """Each change of the fallen detector's state is a ``control`` event and a message."""
        core = self.core
        for tr in transitions:
            state = "fallen" if tr.fallen else "recovered"
            changes = {"state": state, "reason": core.fallen.describe()}
            core.add_event({"step": tr.step, "t": tr.t, "kind": "control", "changes": changes})
            core.notify(FallChanged(fallen=tr.fallen, t=tr.t))
            core.dirty = True

    # ------------------------------------------------------------------ the tick
    def tick(self, budget: float, jitter: float = 0.0, tick_period: float = 1 / 60) -> None:
        """One pass of the loop: step what the wall clock says is due (within ``budget`` s of
        compute), re-sync if more than ``resync_threshold`` s of wall clock behind, and flush a
        batch to the clients when one is due. Skipped if a request holds the lock."""
        core = self.core
        if not core.lock.acquire(blocking=False):
            return
        try:
            now = core.clock()
            if core.running:
                pacer = core.pacer
                k = core.sim.k
                if self.needs_anchor:
                    pacer.anchor(now - tick_period, k)
                    self.needs_anchor = False
                threshold = core.settings.resync_threshold  # wall s
                if pacer.overdue(now, k, threshold, allowance=tick_period):  # held up: skip, don't race
                    skipped = pacer.resync(now - tick_period, k)
                    core.add_control_event({"resync": skipped})
                n = self.cap_steps(pacer.due(now) - k)
                if n > 0:
                    self.advance(n, deadline=now + budget)
                self._paced(core.clock(), jitter)
            else:
                core.lag = 0.0
            self._publish(now, tick_period)
        finally:
            core.lock.release()

    def _paced(self, done: float, jitter: float) -> None:
        """After stepping, at wall time ``done``: the lag, a re-sync if the run cannot keep up, the RTF's record."""
        core = self.core
        pacer = core.pacer
        k = core.sim.k
        core.lag = lag = pacer.lag(done, k)
        core.jitter = jitter
        if core.running and lag > core.settings.resync_threshold:  # cannot keep up (Pacer.overdue, no allowance)
            skipped = pacer.resync(done, k)
            core.add_control_event({"resync": skipped})
        pacer.record(done, k)

    def _publish(self, now: float, tick_period: float) -> None:
        """The run library's checkpoint if due, and a batch to the clients when one is due (:meth:`flush_due`)."""
        core = self.core
        if core.recorder is not None:
            core.recorder.checkpoint(now)
        if self.flush_due(now, tick_period, 1.0 / core.settings.stream_hz, HEARTBEAT):
            core.flush(force=True)

    def flush_due(self, now: float, tick_period: float, stream_period: float, heartbeat: float) -> bool:
        """The stream's batch rule at wall time ``now`` (s): with news (rows, events or changes
        not sent) a batch is due on a fixed schedule of ``stream_period`` s (half a tick early
        at most, so late ticks do not lower the average rate), else a heartbeat every
        ``heartbeat`` s. When due, the schedule moves on (restarted when far off) and True is
        returned: the caller sends the batch."""
        if self.core.has_news():
            period = stream_period
            due = now >= self.next_flush - 0.5 * tick_period
        else:
            period = heartbeat
            due = now - self.last_flush >= heartbeat
        if due:
            self.last_flush = now
            upcoming = self.next_flush + period
            if not now - period <= upcoming <= now + period:  # first batch, or far off: restart
                upcoming = now + period
            self.next_flush = upcoming
        return due
