"""The server's log budgets: per-session and server-wide byte limits, checked before any work starts.

Each session may hold at most ``row_limit`` rows: the fewer of ``max_run_time / dt`` and
``session_log_budget / sim_core.budget.ROW_BYTES``; a running session pauses there with the reason. Each session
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

from sim_core import budget as B
from sim_core.config import substeps

from .errors import BudgetExceededError
from .settings import Settings

if TYPE_CHECKING:
    from .session import Session


def row_limit(settings: Settings, dt: float) -> tuple[int, str]:
    """(most rows a session at control period ``dt`` s may log, the pause note when it gets there)."""
    by_time = math.floor(settings.max_run_time / dt + 1e-9)
    by_bytes = B.rows_within(settings.session_log_budget)
    if by_bytes < by_time:
        note = (
            f"budget reached: the log holds {B.describe(by_bytes)}, the session's budget of "
            f"{B.human(settings.session_log_budget)} (IWIP_SESSION_LOG_BUDGET); reset to continue"
        )
        return by_bytes, note
    note = f"reached the server's max_run_time of {settings.max_run_time:g} s of simulation; reset to continue"
    return by_time, note


def reservation(settings: Settings, dt: float) -> int:
    """Bytes a session at control period ``dt`` s reserves from the server-wide budget."""
    return B.log_bytes(row_limit(settings, dt)[0])


def smallest_dt(session: Session) -> float:
    """The smallest control period the session runs or will run after its next reset, s."""
    pending = session.sim.pending.get("sim.dt")
    return min(session.sim.dt, float(pending)) if pending is not None else session.sim.dt


def _estimate(rows: int, budget: int, **extra: Any) -> dict[str, Any]:
    return {"rows": rows, "bytes": B.log_bytes(rows), "budget": budget, "row_bytes": B.ROW_BYTES, **extra}


def check_reservation(settings: Settings, others: Iterable[Session], dt: float, what: str) -> None:
    """Refuse (409) ``what`` if a session at ``dt`` s beside ``others`` would break the server's budget."""
    taken = sum(reservation(settings, smallest_dt(s)) for s in others)
    rows = row_limit(settings, dt)[0]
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
    check_reservation(settings, others, min(session.sim.dt, float(new_dt)), f"sim.dt = {new_dt:g} s")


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
    """Refuse (409) a step request that would take the session's log beyond its row limit or
    ask for too much work; called before anything changes."""
    with session.lock:
        k, dt, config = session.sim.k, session.sim.dt, session.sim.config
    limit, note = row_limit(settings, dt)
    if k + steps > limit:
        budget = min(settings.session_log_budget, B.log_bytes(limit))
        raise BudgetExceededError(
            f"{steps:,} more steps at dt = {dt:g} s would take the log to {B.describe(k + steps)}, beyond its limit of "
            f"{limit:,} rows ({B.human(B.log_bytes(limit))}; {k:,} used): {note.split(';')[0]}",
            _estimate(k + steps, budget, limit_rows=limit, used_rows=k),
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
