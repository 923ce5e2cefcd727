"""A session's changes: run control, parameters, pushes, scheduled events, a fork and a restored run."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from server.realtime import tickstate as T
from server.sessions.chunked import step_in_chunks
from server.sessions.errors import SessionError
from server.sessions.state import SessionState
from server.streaming.queue import dumps
from sim_core import REGISTRY, Simulation
from sim_core.config.values import to_json
from sim_core.engine.simulation import Event

if TYPE_CHECKING:
    from server.sessions.live_metrics import RunningMetrics


class SessionChanges(SessionState):
    """The changes' side of :class:`server.sessions.session.Session`: every change reaches the simulation
    here, under the session's lock, at a control-step boundary (the module docstring of
    ``server/sessions/session.py``).
    What it uses of the session: :class:`server.sessions.state.SessionState`."""

    def _room_for_a_change(self) -> None:
        """Refuse a change (409) once the run holds ``max_run_events`` of them: every change since
        the reset stays in memory (replay document, fork), so their number is bounded; a reset
        starts a new count."""
        cap = self.settings.max_run_events
        if len(self.sim.events) >= cap:
            raise SessionError(
                f"session {self.id!r}: this run holds {cap} changes, the most a run keeps "
                "(IWIP_MAX_RUN_EVENTS); reset to continue (the run is kept in the run library)"
            )

    def set_params(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Apply validated ``changes`` from the next control step (non-live keys at the next reset).

        Raises :class:`sim_core.ConfigError` (nothing changed) on a value the simulation refuses.
        """
        with self.lock:
            self._room_for_a_change()
            clean = self.sim.set(changes)
            self._event(self.sim.events[-1].to_json())
            self._dirty = True
            live = {k: v for k, v in clean.items() if REGISTRY[k].live}
            pending = {k: v for k, v in clean.items() if not REGISTRY[k].live}
            return {"applied": to_json(live), "pending": to_json(pending), "step": self.sim.k, "t": self.sim.t}

    def push(
        self, force: float | None = None, duration: float | None = None, height: float | None = None
    ) -> dict[str, Any]:
        """Trigger the punctual push at the next control step (force in N, duration in s,
        height above the pivot in m)."""
        with self.lock:
            if self.sim.diverged:
                raise SessionError(f"session {self.id!r} has diverged ({self.reason}); reset it first")
            self._room_for_a_change()
            clean = self.sim.push(force=force, duration=duration, height=height)
            self._event(self.sim.events[-1].to_json())
            return {"step": self.sim.k, "t": self.sim.t, "changes": to_json(clean)}

    def hold_push(self, force: float, height: float | None = None) -> dict[str, Any]:
        """Hold the push by mouse from the next control step: ``force`` N (0: release) at
        ``height`` m above the pivot (``Simulation.hold_push``; ``server/sessions/perturb.py``)."""
        with self.lock:
            if self.sim.diverged and force != 0.0:
                raise SessionError(f"session {self.id!r} has diverged ({self.reason}); reset it first")
            if force != 0.0:  # a release always goes through: a held force never sticks
                self._room_for_a_change()
            clean = self.sim.hold_push(force, height)
            self._event(self.sim.events[-1].to_json())
            return {"step": self.sim.k, "t": self.sim.t, "changes": to_json(clean)}

    def control(
        self,
        action: str,
        speed: float | None = None,
        new_sim: Simulation | None = None,
        steps: int | None = None,
        changes: dict[str, Any] | None = None,
        variant: int | None = None,
    ) -> None:
        """Run control: ``action`` start/pause/reset/step, an optional speed factor and an optional
        replacement simulation (new preset or controller: the log restarts; ``variant`` names the
        preset's variant it was built with). All checks come first.

        ``step`` runs in chunks of ``step_chunk_time`` s of wall clock, each under the lock and
        sent to the clients as it is done; any later control request (or the server stopping)
        ends it at its next chunk."""
        n = 0
        with self.lock:
            self._step_token += 1
            token = self._step_token
            fresh = new_sim is not None or action == "reset"
            if action in ("start", "step") and self.sim.diverged and not fresh:
                raise SessionError(f"session {self.id!r} has diverged ({self.reason}); reset it first")
            if new_sim is not None:
                self._flush(force=True)
                self.archive("reset")
                self.sim = new_sim
                self.variant = variant
                self._restarted()
            elif action == "reset":
                self._flush(force=True)
                self.archive("reset")
                self.sim.reset()
                self._restarted()
            if speed is not None:
                self.pacer.anchor(self._clock(), self.sim.k, speed=speed)
            if action == "start":
                self.running = True
                self.note = None
                self._needs_anchor = True
            elif action == "pause":
                self.running = False
            elif action == "step":
                self.running = False
                # windowed: checkpoints free memory as the request goes on, so each chunk is capped instead
                n = self._cap_steps(steps or 1) if self.recorder is None else self._cap_time(steps or 1)
            self._dirty = True
            event = dict(changes or {"action": action})
            if fresh:  # a new run's first event names the speed and variant it starts with (server/runs/restore.py)
                if self.variant is not None:
                    event.setdefault("variant", self.variant)
                if self.pacer.speed != 1.0:
                    event.setdefault("speed", self.pacer.speed)
            self._control_event(event)
        if n > 0:
            step_in_chunks(self, n, token, self.settings.step_chunk_time)

    def step_chunk(self, n: int, token: int) -> int | None:
        """Under the lock: ``n`` control steps (fewer on divergence), their rows sent to the
        clients; None (nothing done) once a later control request superseded ``token`` or
        the server is stopping."""
        with self.lock:
            if token != self._step_token or self.stopping.is_set() or self.sim.diverged:
                return None
            done = 0
            while done < n:
                m = self._cap_steps(n - done)  # windowed: rows the library has not taken yet stay within the limit
                if m == 0:
                    break
                got = self._advance(m, deadline=math.inf)
                done += got
                self._flush()
                if self.recorder is not None:  # capped: hand the rows over now to make room (never waits)
                    self.recorder.checkpoint(self._clock(), force=m < n - done + got)
                if got < m:
                    break  # diverged
            return done

    def pause(self, note: str | None = None) -> None:
        """Pause the session, saying why (shown as its ``reason``)."""
        with self.lock:
            if self.running:
                self.running = False
                self.note = note
                self._dirty = True
                self._control_event({"action": "pause", "reason": note})

    def fail(self, exc: BaseException) -> None:
        """An unexpected error while stepping: pause with the error as the reason."""
        with self.lock:
            self.running = False
            self.note = f"internal error: {exc!r}"
            self._dirty = True

    def adopt_fork(self, forked: Simulation, metrics: RunningMetrics, parent_run: str | None = None) -> None:
        """Continue with ``forked``, a run whose rows before its step ``forked.k`` are this run's
        (``server/sessions/timeline.py``); ``metrics`` are those of its rows; ``parent_run``: this run's id
        in the library (archived), whose rows stand for those the fork's window dropped. Clients
        get a ``fork`` message: drop what they hold from ``step`` on, the rows from there follow."""
        with self.lock:
            self._flush(force=True)
            self.sim = forked
            self._restarted(announce=False)
            if self.recorder is not None:
                self.recorder.continue_fork(parent_run)
            self.metrics = metrics
            self._published = forked.k
            self._events.extend(e.to_json() for e in forked.events)
            self.tick_state[T.EVENTS] = len(self._events)
            self._events_published = len(self._events)
            self._control_event({"action": "fork", "step": forked.k, "t": forked.t})
            if self.subscribers:
                msg = dumps(
                    {
                        "type": "fork",
                        "step": forked.k,
                        "t": forked.t,
                        "status": self.status(),
                        "config": to_json(forked.config),
                    }
                )
                for sub in list(self.subscribers):
                    sub.offer(msg)
            self._emit({"type": "fork", "step": forked.k})

    def resume_run(self, run_id: str | None, events: list[dict[str, Any]], metrics: RunningMetrics, note: str) -> None:
        """In a session just made around ``sim`` (``SessionManager.adopt``): continue a run
        re-simulated from the run library (``server/runs/restore.py``), paused with
        ``note``: ``sim`` holds its rows up to its step, ``events`` are its stored events and
        ``metrics`` those of its rows; ``run_id``: the library's run, recorded on from here."""
        with self.lock:
            self.metrics = metrics
            self._published = self.sim.k
            self._events.extend(events)  # (a new list: _restarted)
            self.tick_state[T.EVENTS] = len(self._events)
            self._events_published = len(self._events)
            if self.recorder is not None and run_id is not None:
                self.recorder.resume(run_id, events_saved=len(self._events))
            self.running = False
            self.note = note
            self._control_event({"action": "restore", "reason": note})

    def schedule(self, events: list[Event]) -> None:
        """Apply ``events`` (``set``/``push``, steps >= the current one) as the run reaches
        their steps, exactly as :func:`sim_core.engine.simulation.replay` does; a reset drops them."""
        with self.lock:
            self._scheduled = sorted(events, key=lambda e: e.step)
            self.tick_state[T.SCHEDULED] = len(self._scheduled)
