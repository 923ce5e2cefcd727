"""What a session tells its in-process listeners (the 3D scene, the grants, jobs): one frozen dataclass per notice.

A listener is ``listener(session_id, notice)``; it runs on the thread that made the change
(the loop's or a request's) while the session's lock is held, so it must be quick and must
not block. The stream's messages to browsers are another thing: ``server/streaming/messages.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Created:
    """The session exists (created, or a restored run adopted)."""


@dataclass(frozen=True)
class Deleted:
    """The session is gone; its streams close with ``code`` (4410 deleted, 1001 lab stopping)."""

    reason: str
    code: int


@dataclass(frozen=True)
class Revoked:
    """Browsers not in ``members`` lost the session (a revoked share key): their streams and 3D views close (4403)."""

    members: frozenset[str]
    reason: str


@dataclass(frozen=True)
class EventNotice:
    """A change of the run: ``event`` is the log's event (``{"step", "t", "kind", "changes"}``;
    kind ``set``, ``push`` or ``control``; a push has ``push.t``/``push.force``/``push.duration``)."""

    event: dict[str, Any]


@dataclass(frozen=True)
class Restarted:
    """The run restarted at t = 0 (the log too)."""


@dataclass(frozen=True)
class Diverged:
    """The simulation diverged at ``t`` s (and paused): ``reason`` says how."""

    reason: str | None
    t: float | None


@dataclass(frozen=True)
class FallChanged:
    """The pendulum fell (``fallen``) or recovered at ``t`` s (``server/sessions/fallen.py``)."""

    fallen: bool
    t: float


@dataclass(frozen=True)
class Forked:
    """The run resumed from control step ``step``: what was after it is gone."""

    step: int


Notice = Created | Deleted | Revoked | EventNotice | Restarted | Diverged | FallChanged | Forked
Listener = Callable[[str, Notice], None]
"""``listener(session_id, notice)``: called on the thread that made the change; must not block."""
