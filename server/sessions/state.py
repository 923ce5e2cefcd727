"""What a session's parts expect of it: the attributes and methods of :class:`server.sessions.session.Session` they share, declared once for the type checker."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import threading
    from collections.abc import Callable

    import numpy as np

    from server.realtime.pacing import Pacer
    from server.realtime.session_lock import SessionLock
    from server.runs.recorder import SessionRecorder
    from server.sessions.fallen import FallenDetector
    from server.sessions.live_metrics import RunningMetrics
    from server.settings import Settings
    from server.streaming.queue import Subscriber
    from server.streaming.status import StatusSnapshot
    from sim_core import Simulation
    from sim_core.engine.simulation import Event


class SessionState:
    """The base of a session's parts (``session_loop.py``, ``session_changes.py``,
    ``session_clients.py``): nothing at run time; for the type checker, what each part may use
    of the session, set in ``Session.__init__`` and ``Session._restarted`` (the ``tick_state``
    entries are ``Session``'s descriptors) or defined by ``Session`` and the other parts."""

    if TYPE_CHECKING:
        id: str
        tick_state: np.ndarray
        sim: Simulation
        settings: Settings
        lock: SessionLock
        stopping: threading.Event
        pacer: Pacer
        metrics: RunningMetrics
        fallen: FallenDetector
        recorder: SessionRecorder | None
        subscribers: set[Subscriber]
        variant: int | None
        running: bool
        note: str | None
        lag: float
        jitter: float
        last_active: float
        _clock: Callable[[], float]
        _cost: float | None
        _room_until: int
        _published: int
        _needs_anchor: bool
        _dirty: bool
        _events: list[dict[str, Any]]
        _events_published: int
        _scheduled: list[Event]
        _step_token: int
        _limits_key: tuple[Any, ...] | None
        _limits: tuple[int, str, int | None]

        @property
        def reason(self) -> str | None: ...
        def status(self) -> dict[str, Any]: ...
        def status_snapshot(self) -> StatusSnapshot: ...
        def archive(self, reason: str) -> str | None: ...
        def touch(self) -> None: ...
        def _keep(self) -> None: ...
        def _event(self, event: dict[str, Any]) -> None: ...
        def _control_event(self, changes: dict[str, Any]) -> None: ...
        def _emit(self, message: dict[str, Any]) -> None: ...
        def _restarted(self, announce: bool = True) -> None: ...
        def _flush(self, force: bool = False) -> None: ...
        def _replan(self) -> None: ...
        def _cap_steps(self, n: int) -> int: ...
        def _cap_time(self, n: int) -> int: ...
        def _advance(self, n: int, deadline: float) -> int: ...
