"""A session's changes: run control, parameters, pushes, scheduled events, a fork and a restored run."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from server.realtime.session_loop import SessionLoop
from server.sessions.chunked import step_in_chunks
from server.sessions.core import SessionCore
from server.sessions.errors import SessionError
from server.sessions.notices import Forked
from server.streaming.messages import Fork
from sim_core import REGISTRY, Simulation
from sim_core.config.values import to_json
from sim_core.engine.simulation import Event

if TYPE_CHECKING:
    from server.sessions.live_metrics import RunningMetrics


class SessionChanges:
    """The changes' side of a session (``core``): every change reaches the simulation here,
    under the session's lock, at a control-step boundary (the module docstring of
    ``server/sessions/session.py``); ``loop`` is the session's loop part (the log's room,
    stepping), ``restarted(announce)`` the session's bookkeeping of a new run."""

    def __init__(self, core: SessionCore, loop: SessionLoop, restarted: Callable[[bool], None]) -> None:
        self.core = core
        self.loop = loop
        self._restarted = restarted
        self._step_token = 0  # bumped by every control request: ends an in-flight step request

    def _room_for_a_change(self) -> None:
        """Refuse a change (409) once the run holds ``max_run_events`` of them: every change since
        the reset stays in memory (replay document, fork), so their number is bounded; a reset
        starts a new count."""
        core = self.core
        cap = core.settings.max_run_events
        if len(core.sim.events) >= cap:
            raise SessionError(
                f"session {core.id!r}: this run holds {cap} changes, the most a run keeps "
                "(IWIP_MAX_RUN_EVENTS); reset to continue (the run is kept in the run library)"
            )

    def set_params(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Apply validated ``changes`` from the next control step (non-live keys at the next reset).

        Raises :class:`sim_core.ConfigError` (nothing changed) on a value the simulation refuses.
        """
        core = self.core
        with core.lock:
            self._room_for_a_change()
            clean = core.sim.set(changes)
            core.add_event(core.sim.events[-1].to_json())
            core.dirty = True
            live = {k: v for k, v in clean.items() if REGISTRY[k].live}
            pending = {k: v for k, v in clean.items() if not REGISTRY[k].live}
            return {"applied": to_json(live), "pending": to_json(pending), "step": core.sim.k, "t": core.sim.t}

    def push(
        self, force: float | None = None, duration: float | None = None, height: float | None = None
    ) -> dict[str, Any]:
        """Trigger the punctual push at the next control step (force in N, duration in s,
        height above the pivot in m)."""
        core = self.core
        with core.lock:
            if core.sim.diverged:
                raise SessionError(f"session {core.id!r} has diverged ({core.reason}); reset it first")
            self._room_for_a_change()
            clean = core.sim.push(force=force, duration=duration, height=height)
            core.add_event(core.sim.events[-1].to_json())
            return {"step": core.sim.k, "t": core.sim.t, "changes": to_json(clean)}

    def hold_push(self, force: float, height: float | None = None) -> dict[str, Any]:
        """Hold the push by mouse from the next control step: ``force`` N (0: release) at
        ``height`` m above the pivot (``Simulation.hold_push``; ``server/sessions/perturb.py``)."""
        core = self.core
        with core.lock:
            if core.sim.diverged and force != 0.0:
                raise SessionError(f"session {core.id!r} has diverged ({core.reason}); reset it first")
            if force != 0.0:  # a release always goes through: a held force never sticks
                self._room_for_a_change()
            clean = core.sim.hold_push(force, height)
            core.add_event(core.sim.events[-1].to_json())
            return {"step": core.sim.k, "t": core.sim.t, "changes": to_json(clean)}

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
        core = self.core
        n = 0
        with core.lock:
            self._step_token += 1
            token = self._step_token
            fresh = new_sim is not None or action == "reset"
            if action in ("start", "step") and core.sim.diverged and not fresh:
                raise SessionError(f"session {core.id!r} has diverged ({core.reason}); reset it first")
            if new_sim is not None:
                core.flush(force=True)
                core.archive("reset")
                core.sim = new_sim
                core.variant = variant
                self._restarted(True)
            elif action == "reset":
                core.flush(force=True)
                core.archive("reset")
                core.sim.reset()
                self._restarted(True)
            if speed is not None:
                core.pacer.anchor(core.clock(), core.sim.k, speed=speed)
            if action == "start":
                core.running = True
                core.note = None
                self.loop.needs_anchor = True
            elif action == "pause":
                core.running = False
            elif action == "step":
                core.running = False
                # windowed: checkpoints free memory as the request goes on, so each chunk is capped instead
                n = self.loop.cap_steps(steps or 1) if core.recorder is None else self.loop.cap_time(steps or 1)
            core.dirty = True
            event = dict(changes or {"action": action})
            if fresh:  # a new run's first event names the speed and variant it starts with (server/runs/restore.py)
                if core.variant is not None:
                    event.setdefault("variant", core.variant)
                if core.pacer.speed != 1.0:
                    event.setdefault("speed", core.pacer.speed)
            core.add_control_event(event)
        if n > 0:
            step_in_chunks(self, n, token, core.settings.step_chunk_time)

    def step_chunk(self, n: int, token: int) -> int | None:
        """Under the lock: ``n`` control steps (fewer on divergence), their rows sent to the
        clients; None (nothing done) once a later control request superseded ``token`` or
        the server is stopping."""
        core = self.core
        with core.lock:
            if token != self._step_token or core.stopping.is_set() or core.sim.diverged:
                return None
            done = 0
            while done < n:
                m = self.loop.cap_steps(n - done)  # windowed: rows the library has not taken yet stay within the limit
                if m == 0:
                    break
                got = self.loop.advance(m, deadline=math.inf)
                done += got
                core.flush()
                if core.recorder is not None:  # capped: hand the rows over now to make room (never waits)
                    core.recorder.checkpoint(core.clock(), force=m < n - done + got)
                if got < m:
                    break  # diverged
            return done

    def pause(self, note: str | None = None) -> None:
        """Pause the session, saying why (shown as its ``reason``)."""
        core = self.core
        with core.lock:
            if core.running:
                core.running = False
                core.note = note
                core.dirty = True
                core.add_control_event({"action": "pause", "reason": note})

    def fail(self, exc: BaseException) -> None:
        """An unexpected error while stepping: pause with the error as the reason."""
        core = self.core
        with core.lock:
            core.running = False
            core.note = f"internal error: {exc!r}"
            core.dirty = True

    def adopt_fork(self, forked: Simulation, metrics: RunningMetrics, parent_run: str | None = None) -> None:
        """Continue with ``forked``, a run whose rows before its step ``forked.k`` are this run's
        (``server/sessions/timeline.py``); ``metrics`` are those of its rows; ``parent_run``: this run's id
        in the library (archived), whose rows stand for those the fork's window dropped. Clients
        get a ``fork`` message: drop what they hold from ``step`` on, the rows from there follow."""
        core = self.core
        with core.lock:
            core.flush(force=True)
            core.sim = forked
            self._restarted(False)
            if core.recorder is not None:
                core.recorder.continue_fork(parent_run)
            core.metrics = metrics
            core.rows_sent = forked.k
            core.run_events.extend(e.to_json() for e in forked.events)
            core.events_sent = len(core.run_events)
            core.add_control_event({"action": "fork", "step": forked.k, "t": forked.t})
            if core.subscribers:
                msg = Fork(forked.k, forked.t, core.status(), to_json(forked.config)).to_json()
                for sub in list(core.subscribers):
                    sub.offer(msg)
            core.notify(Forked(step=forked.k))

    def resume_run(self, run_id: str | None, events: list[dict[str, Any]], metrics: RunningMetrics, note: str) -> None:
        """In a session just made around ``sim`` (``SessionManager.adopt``): continue a run
        re-simulated from the run library (``server/runs/restore.py``), paused with
        ``note``: ``sim`` holds its rows up to its step, ``events`` are its stored events and
        ``metrics`` those of its rows; ``run_id``: the library's run, recorded on from here."""
        core = self.core
        with core.lock:
            core.metrics = metrics
            core.rows_sent = core.sim.k
            core.run_events.extend(events)  # (a new list: _restarted)
            core.events_sent = len(core.run_events)
            if core.recorder is not None and run_id is not None:
                core.recorder.resume(run_id, events_saved=len(core.run_events))
            core.running = False
            core.note = note
            core.add_control_event({"action": "restore", "reason": note})

    def schedule(self, events: list[Event]) -> None:
        """Apply ``events`` (``set``/``push``, steps >= the current one) as the run reaches
        their steps, exactly as :func:`sim_core.engine.simulation.replay` does; a reset drops them."""
        core = self.core
        with core.lock:
            core.scheduled = sorted(events, key=lambda e: e.step)
