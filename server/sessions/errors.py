"""Errors of the session layer, each with the HTTP status the API answers it with."""

from __future__ import annotations

from typing import Any


class SessionError(Exception):
    """A request that cannot be carried out in the session's current state (HTTP 409)."""

    status_code = 409

    def body(self) -> dict[str, Any]:
        """The JSON answer: ``{"detail": message}``."""
        return {"detail": str(self)}


class UnknownSessionError(SessionError, LookupError):
    """No session has this id (HTTP 404; also a LookupError for in-process callers)."""

    status_code = 404

    def __init__(self, session_id: str) -> None:
        super().__init__(f"unknown session {session_id!r}")
        self.session_id = session_id


class SessionLimitError(SessionError):
    """The server already holds its maximum number of sessions (HTTP 409)."""

    def __init__(self, limit: int) -> None:
        super().__init__(f"session limit reached: {limit} sessions exist (IWIP_MAX_SESSIONS); delete one first")
        self.limit = limit


class OwnerSessionLimitError(SessionError):
    """This browser already created its maximum number of sessions (HTTP 409)."""

    def __init__(self, limit: int) -> None:
        super().__init__(
            f"session limit of this browser reached: it created {limit} sessions that still exist"
            " (IWIP_MAX_SESSIONS_PER_OWNER); delete one first"
        )
        self.limit = limit


class BudgetExceededError(SessionError):
    """A request whose log or work would exceed a budget (HTTP 409); the answer carries the estimate."""

    def __init__(self, message: str, estimate: dict[str, Any]) -> None:
        super().__init__(message)
        self.estimate = estimate

    def body(self) -> dict[str, Any]:
        """``{"detail": message, "estimate": {rows, bytes, budget, ...}}``."""
        return {"detail": str(self), "estimate": self.estimate}


class RowsMissingError(SessionError):
    """An export of rows the run library does not have: lost (HTTP 410) or not written yet while
    its writes fail (HTTP 409); the answer names the step range (``missing``)."""

    def __init__(self, first_step: int, stop_step: int, dt: float, *, gone: bool, why: str) -> None:
        last = stop_step - 1
        what = f"steps {first_step}..{last} (t = {first_step * dt:g}-{last * dt:g} s)"
        head = f"the run library no longer has {what}" if gone else f"the run library does not have {what} yet"
        super().__init__(f"{head}: {why}")
        self.status_code = 410 if gone else 409
        self.missing = {
            "first_step": first_step,
            "stop_step": stop_step,
            "t0": first_step * dt,
            "t1": last * dt,
            "lost": gone,
        }

    def body(self) -> dict[str, Any]:
        """``{"detail": message, "missing": {first_step, stop_step, t0, t1 (s), lost}}``."""
        return {"detail": str(self), "missing": self.missing}
