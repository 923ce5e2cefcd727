"""The server's log budgets: per-session and server-wide byte limits, checked before any work starts.

A session recorded in the run library keeps a window of ``window_rows`` rows in memory (older
ones are in the library); it may hold up to three windows while the library's writer is behind
and pauses there. A session without the library holds every row since its reset, at most
``session_log_budget / sim_core.engine.budget.ROW_BYTES`` (and ``max_run_time / dt`` if set), and
pauses there with the reason. Each session
*reserves* those rows' bytes at the smallest control period it may run (its ``sim.dt`` or a
pending one), and the reservations of every session together stay within
``server_log_budget``: a new session, a preset change or a ``sim.dt`` change that would break
that is refused (409 with the estimate), as is a step request beyond the session's row limit
or one asking for more than ``max_request_substeps`` RK4 substeps (steps x substeps).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from server.sessions.errors import BudgetExceededError
from server.settings import Settings
from sim_core.config.values import substeps
from sim_core.engine import budget as B

if TYPE_CHECKING:
    from server.sessions.session import Session


def window_rows(settings: Settings, dt: float) -> int:
    """Rows a session recorded in the run library keeps in memory: ``log_window / dt``, at most
    a third of its ``row_limit`` (the rest is room for checkpoints the disk has not taken yet)."""
    return max(1, min(math.ceil(settings.log_window / dt - 1e-9), B.rows_within(settings.session_log_budget) // 3))


def time_limit(settings: Settings, dt: float) -> int | None:
    """Steps after which a running session pauses (``max_run_time / dt``; None: no such limit)."""
    if settings.max_run_time is None:
        return None
    return math.floor(settings.max_run_time / dt + 1e-9)


def row_cap(settings: Settings, dt: float, windowed: bool = False) -> tuple[int, str]:
    """(most rows a session at control period ``dt`` s holds in memory, which limit that is:
    ``window``, ``bytes`` or ``time``), without the words of :func:`row_limit` (the loop asks
    every tick).

    ``windowed`` (recorded in the run library): three windows (``window_rows``), reached only
    when the library's writer falls behind; otherwise every row since the reset, within
    ``session_log_budget`` and ``max_run_time``."""
    by_bytes = B.rows_within(settings.session_log_budget)
    if windowed:
        return min(by_bytes, 3 * window_rows(settings, dt)), "window"
    by_time = time_limit(settings, dt)
    if by_time is None or by_bytes < by_time:
        return by_bytes, "bytes"
    return by_time, "time"


def row_limit(settings: Settings, dt: float, windowed: bool = False) -> tuple[int, str]:
    """(:func:`row_cap`'s rows, the pause note there)."""
    rows, which = row_cap(settings, dt, windowed)
    return rows, limit_note(settings, rows, which)


def limit_note(settings: Settings, rows: int, which: str) -> str:
    """The pause note at :func:`row_cap`'s limit of ``rows`` rows set by ``which``."""
    if which == "window":
        return (
            f"budget reached: {B.describe(rows)} wait in memory for the run library (the disk is slower than "
            f"the data), three log windows within the session's budget of {B.human(settings.session_log_budget)}; "
            "start to continue"
        )
    if which == "bytes":
        return (
            f"budget reached: the log holds {B.describe(rows)}, the session's budget of "
            f"{B.human(settings.session_log_budget)} (IWIP_SESSION_LOG_BUDGET); reset to continue"
        )
    return time_note(settings)


def time_note(settings: Settings) -> str:
    """The pause note at ``max_run_time``."""
    return f"reached the server's max_run_time of {settings.max_run_time:g} s of simulation; reset to continue"


def reservation(settings: Settings, dt: float, windowed: bool = False) -> int:
    """Bytes a session at control period ``dt`` s reserves from the server-wide budget."""
    return B.log_bytes(row_limit(settings, dt, windowed)[0])


def smallest_dt(session: Session) -> float:
    """The smallest control period the session runs or will run after its next reset, s."""
    pending = session.sim.pending.get("sim.dt")
    return min(session.sim.dt, float(pending)) if pending is not None else session.sim.dt


def _estimate(rows: int, budget: int, **extra: Any) -> dict[str, Any]:
    return {"rows": rows, "bytes": B.log_bytes(rows), "budget": budget, "row_bytes": B.ROW_BYTES, **extra}


def check_reservation(
    settings: Settings, others: Iterable[Session], dt: float, what: str, windowed: bool | None = None
) -> None:
    """Refuse (409) ``what`` if a session at ``dt`` s beside ``others`` would break the server's budget
    (``windowed``: whether that session is recorded in the run library; None: ``settings.runlib``)."""
    windowed = settings.runlib if windowed is None else windowed
    taken = sum(reservation(settings, smallest_dt(s), s.recorder is not None) for s in others)
    rows = row_limit(settings, dt, windowed)[0]
    need = B.log_bytes(rows)
    if taken + need > settings.server_log_budget:
        raise BudgetExceededError(
            f"{what} would reserve a log of {B.describe(rows)} at dt = {dt:g} s, but the sessions already reserve "
            f"{B.human(taken)} of the server's {B.human(settings.server_log_budget)} (IWIP_SERVER_LOG_BUDGET); "
            "delete a session or use a larger sim.dt",
            _estimate(rows, settings.server_log_budget, reserved=taken),
        )


def check_params(settings: Settings, sessions: Iterable[Session], session: Session, changes: Mapping[str, Any]) -> None:
    """Refuse (409) a ``sim.dt`` change whose log at the next reset would not fit the server's budget."""
    new_dt = changes.get("sim.dt")
    if new_dt is None:
        return
    others = [s for s in sessions if s is not session]
    dt = min(session.sim.dt, float(new_dt))
    check_reservation(settings, others, dt, f"sim.dt = {new_dt:g} s", windowed=session.recorder is not None)


def check_work(settings: Settings, steps: int, config: Mapping[str, Any], what: str) -> None:
    """Refuse (409) ``steps`` control steps whose RK4 substeps exceed ``max_request_substeps``."""
    work = steps * substeps(config)
    if work > settings.max_request_substeps:
        raise BudgetExceededError(
            f"{what} would integrate {work:,} RK4 substeps ({steps:,} steps x {substeps(config)}), beyond the "
            f"limit of {settings.max_request_substeps:,} per request (IWIP_MAX_REQUEST_SUBSTEPS)",
            {"substeps": work, "limit": settings.max_request_substeps},
        )


def check_steps(settings: Settings, session: Session, steps: int) -> None:
    """Refuse (409) a step request that would take the session's log beyond its row limit (not
    for a session recorded in the run library: its window moves on) or ``max_run_time``, or ask
    for too much work; called before anything changes."""
    with session.lock:
        k, dt, config = session.sim.k, session.sim.dt, session.sim.config
    held = k
    windowed = session.recorder is not None
    limit, note = row_limit(settings, dt, windowed)
    if windowed:  # checkpoints free memory as the request goes on; the session pauses if the disk falls behind
        limit, held = B.rows_within(2**62), 0
    by_time = time_limit(settings, dt)
    if by_time is not None and k + steps > by_time:
        limit, note, held = by_time, time_note(settings), k
    if held + steps > limit:
        budget = min(settings.session_log_budget, B.log_bytes(limit))
        raise BudgetExceededError(
            f"{steps:,} more steps at dt = {dt:g} s would take the log to {B.describe(held + steps)}, beyond its limit of "
            f"{limit:,} rows ({B.human(B.log_bytes(limit))}; {held:,} used): {note.split(';')[0]}",
            _estimate(held + steps, budget, limit_rows=limit, used_rows=held),
        )
    check_work(settings, steps, config, f"{steps:,} steps")


def check_run(settings: Settings, config: Mapping[str, Any], duration: float, what: str) -> None:
    """Refuse (409) a headless run of ``duration`` s (compare) whose log or work would not fit."""
    dt = float(config["sim.dt"])
    rows = B.rows_for(duration, dt)
    if B.log_bytes(rows) > settings.session_log_budget:
        raise BudgetExceededError(
            f"{what} of {duration:g} s at dt = {dt:g} s would need a log of {B.describe(rows)}, beyond the "
            f"session budget of {B.human(settings.session_log_budget)} (IWIP_SESSION_LOG_BUDGET)",
            _estimate(rows, settings.session_log_budget),
        )
    check_work(settings, rows, config, what)
