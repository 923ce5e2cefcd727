"""A session's loop path: stepping what the wall clock says is due within the log's room, pacing, publishing, checkpoints."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from server.realtime import tickstate as T
from server.realtime.tickstate import flush_due
from server.sessions.budget import limit_note, row_cap, time_limit
from server.sessions.fallen import Transition
from server.sessions.state import SessionState
from server.streaming.queue import Batch

if TYPE_CHECKING:
    pass

HEARTBEAT = 0.5  # s between status-only batches while nothing changes
LOCKSTEP_AHEAD = 1.0  # simulated s of log rows the lockstep path reserves at a time (plan_room)


class SessionLoop(SessionState):
    """The loop's side of :class:`server.sessions.session.Session`: :meth:`tick` (and the lockstep's
    :meth:`plan_room` / :meth:`finish_lockstep`), the log's room, pacing, the batches to the
    clients and the run library's checkpoints.
    What it uses of the session: :class:`server.sessions.state.SessionState`."""

    def _room(self) -> tuple[int, str]:
        """(control steps the session may still take now, which limit bounds them): the log
        budget (rows in memory, ``server/sessions/budget.py``) and ``max_run_time`` if set."""
        sim, settings = self.sim, self.settings
        windowed = self.recorder is not None
        key = (sim.dt, windowed, settings.session_log_budget, settings.log_window, settings.max_run_time)
        if key != self._limits_key:  # the same every tick but for a new dt or new settings
            self._limits_key = key
            self._limits = (*row_cap(settings, sim.dt, windowed), time_limit(settings, sim.dt))
        limit, which, by_time = self._limits
        sim.max_rows = limit
        self._keep()
        k = sim.k
        held = k - min(sim.keep_from, k) if windowed else k
        room = max(0, limit - held)
        if by_time is not None and by_time - k < room:
            room, which = max(0, by_time - k), "time"
        return room, which

    def _cap_steps(self, n: int) -> int:
        """``n`` limited by :meth:`_room`; pauses the session at the limit, saying which."""
        room, which = self._room()
        if n > room and self.recorder is not None:  # hand the rows over first (never waits)
            self.recorder.checkpoint(self._clock(), force=True)
            room, which = self._room()
        if room == 0 and n > 0:
            self.running = False
            self.note = limit_note(self.settings, self._limits[0], which)
            self._dirty = True
        return min(n, room)

    def _cap_time(self, n: int) -> int:
        """``n`` limited by ``max_run_time`` only (if set)."""
        by_time = time_limit(self.settings, self.sim.dt)
        return n if by_time is None else max(0, min(n, by_time - self.sim.k))

    def _advance(self, n: int, deadline: float) -> int:
        """Step up to ``n`` whole control steps, stopping early at wall time ``deadline``."""
        done = 0
        sim = self.sim
        while done < n and not sim.diverged:
            left = n - done
            if self._scheduled:  # an imported run's changes, each at its own step
                due = self._scheduled[0].step - sim.k
                if due <= 0:
                    self._apply_scheduled()
                    continue
                left = min(left, due)
            if self._cost is None:
                chunk = min(left, 16)
            else:
                room = deadline - self._clock()
                chunk = left if room == math.inf else max(1, min(left, int(room / self._cost)))
            t0 = self._clock()
            rows = sim.step(chunk)
            elapsed = self._clock() - t0
            m = rows.shape[0]
            if m:
                self.note_cost(max(elapsed / m, 1e-9))
                self.metrics.update(rows)
                self._announce_falls(self.fallen.update(rows, sim.k - m))
            done += m
            if m < chunk or self._clock() >= deadline:
                break
        if sim.diverged:
            self._diverged()
        return done

    def _diverged(self) -> None:
        """The run just diverged: pause, say so, send the last rows, archive the run."""
        sim = self.sim
        self._replan()
        self.running = False
        self._dirty = True
        self._control_event({"state": "diverged", "reason": sim.diverged_reason})
        self._emit({"type": "diverged", "reason": sim.diverged_reason, "t": sim.diverged_t})
        self._flush(force=True)
        self.archive("diverged")

    def _apply_scheduled(self) -> None:
        sim = self.sim
        while self._scheduled and self._scheduled[0].step <= sim.k:
            ev = self._scheduled.pop(0)
            self.tick_state[T.SCHEDULED] = len(self._scheduled)
            sim.set(ev.changes, kind=ev.kind)
            self._event(sim.events[-1].to_json())
            self._dirty = True

    def _replan(self) -> None:
        """What the frames' plan holds (clients, state, reason, falls) changed: it is made again
        before the next frame (``server/streaming/frames.py``)."""
        self.tick_state[T.PLAN] += 1.0

    def _announce_falls(self, transitions: list[Transition]) -> None:
        """Each change of the fallen detector's state is a ``control`` event and a message."""
        if transitions:
            self._replan()
        for tr in transitions:
            state = "fallen" if tr.fallen else "recovered"
            changes = {"state": state, "reason": self.fallen.describe()}
            self._event({"step": tr.step, "t": tr.t, "kind": "control", "changes": changes})
            self._emit({"type": state, "t": tr.t})
            self._dirty = True

    def tick(self, budget: float, jitter: float = 0.0, tick_period: float = 1 / 60) -> None:
        """One pass of the loop: step what the wall clock says is due (within ``budget`` s of
        compute), re-sync if more than ``resync_threshold`` s of wall clock behind, and flush a
        batch to the clients when one is due. Skipped if a request holds the lock. (Most ticks
        of a running session take the lockstep path instead: ``server/realtime/lockstep.py``.)"""
        if not self.lock.acquire(blocking=False):
            return
        try:
            now = self._clock()
            if self.running:
                pacer = self.pacer
                k = self.sim.k
                if self._needs_anchor:
                    pacer.anchor(now - tick_period, k)
                    self._needs_anchor = False
                threshold = self.settings.resync_threshold  # wall s
                if pacer.overdue(now, k, threshold, allowance=tick_period):  # held up: skip, don't race
                    skipped = pacer.resync(now - tick_period, k)
                    self._control_event({"resync": skipped})
                n = self._cap_steps(pacer.due(now) - k)
                if n > 0:
                    self._advance(n, deadline=now + budget)
                self._paced(self._clock(), jitter)
            else:
                self.lag = 0.0
            self._publish(now, tick_period)
        finally:
            self.lock.release()

    def plan_room(self, n: int) -> bool:
        """Under the lock: room in the log for the ``n`` steps the lockstep's call found due past
        the room last reserved (``tick_state``'s ``ROOM_UNTIL``): the limits rechecked (they only
        loosen as the run goes, rows handed over), about ``LOCKSTEP_AHEAD`` s of rows reserved
        at once; False when there is not room for ``n`` (the tick then takes :meth:`tick`)."""
        sim = self.sim
        k = sim.k
        room = self._room()[0]  # (and the rows the window may drop: _keep)
        if room < n:
            return False
        sim.reserve(min(room, max(n, round(LOCKSTEP_AHEAD / sim.dt))))
        self._room_until = min(k + room, sim.log_start + sim.log_capacity)
        return True

    def finish_lockstep(
        self,
        now: float,
        done_at: float,
        jitter: float,
        tick_period: float,
        *,
        steps: int,
        status: int,
        per_step: float,
        flips: np.ndarray,
    ) -> None:
        """After the compiled call ran ``steps`` of the planned steps (``status``: the kernel's,
        ``per_step``: its wall time per step, s; ``flips``: the rows where the fallen state
        flipped), folded into the metrics and the detector: account for them, pace
        (``done_at``: wall time after the call, s) and publish."""
        sim = self.sim
        if steps or status:
            k0 = sim.k
            rows = sim.commit_steps(steps, status)
            self.note_cost(per_step)
            if flips.shape[0]:
                self._announce_falls(self.fallen.flipped(rows, k0, flips))
            if sim.diverged:
                self._diverged()
        self._paced(done_at, jitter)
        self._publish(now, tick_period)

    def note_cost(self, per_step: float) -> None:
        """Fold a measured wall time per control step (s) into the stepping cost estimate."""
        cost = self._cost
        self._cost = per_step if cost is None else 0.7 * cost + 0.3 * per_step

    def _paced(self, done: float, jitter: float) -> None:
        """After stepping, at wall time ``done``: the lag, a re-sync if the run cannot keep up, the RTF's record."""
        pacer = self.pacer
        k = self.sim.k
        self.lag = lag = pacer.lag(done, k)
        self.jitter = jitter
        if self.running and lag > self.settings.resync_threshold:  # cannot keep up (Pacer.overdue, no allowance)
            skipped = pacer.resync(done, k)
            self._control_event({"resync": skipped})
        pacer.record(done, k)

    def _publish(self, now: float, tick_period: float) -> None:
        """The run library's checkpoint, and a batch to the clients when one is due
        (``server.realtime.tickstate.flush_due``: on a fixed schedule, a heartbeat while nothing changes).
        (The lockstep's call applies the same two rules: ``server/realtime/lockstep.py``.)"""
        self._checkpoint(now)
        if flush_due(self.tick_state, now, self.sim.k, tick_period, 1.0 / self.settings.stream_hz, HEARTBEAT):
            self._flush(force=True)

    def _checkpoint(self, now: float, mirror: bool = False) -> None:
        """The run library's checkpoint if due at wall time ``now`` (s), its schedule mirrored
        when it was taken or ``mirror`` (the lockstep's call found the mirror due: a checkpoint
        taken elsewhere, ``_cap_steps`` or a step request, left it early)."""
        if self.recorder is not None and (self.recorder.checkpoint(now) or mirror):
            self._mirror_recorder()

    def _mirror_recorder(self) -> None:
        """Copy the recorder's checkpoint schedule into ``tick_state`` (``server/realtime/tickstate.py``)."""
        state = self.tick_state
        if self.recorder is None:
            state[T.RECORDED] = 0.0
            return
        state[T.RECORDED] = 1.0
        state[T.CK_LAST], state[T.CK_INTERVAL], state[T.CK_SAVED], state[T.CK_HALF], state[T.CK_BACKOFF] = (
            self.recorder.schedule()
        )

    def _flush(self, force: bool = False) -> None:
        """Send the rows and events not yet sent as one batch to every client, encoded for their views."""
        k = self.sim.k
        events = self._events[self._events_published :]
        if not force and k == self._published and not events:
            return
        subscribers = self.subscribers
        if subscribers:  # no client: no batch
            sim = self.sim
            batch = Batch(self._published, sim.log_rows(self._published, k), events, self.status_snapshot(), sim.dt)
            for sub in list(subscribers):
                batch.encode(sub.view)  # encoded here (the loop's or a step request's thread), once per codec
                sub.offer(batch)
        self._published = k
        self._events_published = len(self._events)
        self._dirty = False
