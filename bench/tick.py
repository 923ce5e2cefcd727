"""``iwip-lab bench --classroom N --profile``: where one loop tick's time goes, per session.

In this process and without a server: N running sessions of a preset in a session manager
with a run library (in a scratch folder, as the server has), one subscriber each reading
the page's view (binary frames of the plotted columns), the loop ticking at ``tick_hz`` in
real time and every client's frame taken and rendered after each tick (``Subscriber.take``, as
the server's sender does, without its wait and send).

Three spans of half ``duration`` each. The first is not instrumented: its CPU time per
session and tick is the figure, with the loop thread's page faults per session and tick (the
logs' pages are mapped ahead of their rows off the loop: ``server/realtime/prefault.py``). The second is the same with every session's own tick instead
of the lockstep call (``IWIP_LOCKSTEP=0``, ``server/realtime/lockstep.py``), for the ratio. The third
wraps the parts of a tick in timers (``perf_counter_ns``; their own cost, measured, is taken
off, and a part's figure leaves out the timed parts it calls) and says where the time goes:
the lockstep's two compiled calls and its Python around them (table, flags), its slots'
refills, the run library's checkpoints, the log's room, finishing and publishing in Python
(the ticks that need it), the due binary batches written by the frames call and the Python
around it (``server/streaming/frames.py``), the batches the other sessions' ``_flush`` makes, the
status (``Session.status_snapshot``: no Status dict is made for a binary client), the
frame's encoding with its status block (once per view), queueing, rendering a client's
frame (its seq and missed stamped), the own ticks' parts if any, and the rest (the loop, the
clients' senders: ``Subscriber.take`` but its stamp).
"""

from __future__ import annotations

import asyncio
import collections
import os
import tempfile
import time
from collections.abc import Callable
from typing import Any

from bench.classroom import page_view


def _targets() -> list[tuple[Any, str, str]]:
    """(owner, attribute, label) of the timed calls."""
    from server.realtime import lockstep
    from server.sessions import fallen, live_metrics, session
    from server.streaming import frames
    from server.streaming import queue as stream
    from sim_core.engine import simulation

    return [
        (lockstep, "_advance_all", "lockstep call 1 (pacing, steps, metrics, falls)"),
        (lockstep, "_finish_all", "lockstep call 2 (count, cost, lag, RTF, dues)"),
        (lockstep.Lockstep, "tick", "the lockstep's Python (table, flags)"),
        (lockstep.Lockstep, "_refresh", "slots refilled (a new simulation or array)"),
        (session.Session, "_checkpoint", "run library checkpoints (rows to its writer)"),
        (session.Session, "plan_room", "the log's room (once a simulated s)"),
        (session.Session, "finish_lockstep", "finishing in Python (falls, re-syncs)"),
        (session.Session, "_publish", "publishing (checkpoint, batch due?)"),
        (frames, "_write_due", "frames call (status blocks, frames: all due)"),
        (frames.FrameWriter, "write", "frames' Python (buffers, Frame objects)"),
        (session.Session, "_flush", "the batch by _flush (without the below)"),
        (session.Session, "tick", "own ticks: Session.tick"),
        (simulation, "run_steps", "own ticks: the compiled kernel"),
        (simulation.Simulation, "step", "own ticks: Simulation.step"),
        (live_metrics.RunningMetrics, "update", "own ticks: running metrics"),
        (fallen.FallenDetector, "update", "own ticks: fallen detector"),
        (session.Session, "status_snapshot", "status (numbers only: no dict)"),
        (stream.Batch, "encode", "encoding (once per view)"),
        (stream.Subscriber, "offer", "queueing to the client"),
        (stream.Subscriber, "offer_frame", "queueing to the client"),
        (stream, "_stamped", "rendering the client's frame (seq, missed)"),
        (stream.Subscriber, "render", "rendering the client's frame (seq, missed)"),
    ]


def _timer(
    spent: collections.Counter[str], calls: collections.Counter[str], nested: list[int]
) -> Callable[[Callable[..., Any], str], Callable[..., Any]]:
    """A wrapper factory: ``spent[label]`` gets the ns of each call's own time (the timed calls
    it makes left out, with their timers), ``calls[label]`` the calls; ``nested`` is the stack of
    the open calls' nested time."""

    def timed(inner: Callable[..., Any], label: str) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter_ns()
            nested.append(0)
            t0 = time.perf_counter_ns()
            try:
                return inner(*args, **kwargs)
            finally:
                span = time.perf_counter_ns() - t0
                spent[label] += span - nested.pop()
                calls[label] += 1
                nested[-1] += time.perf_counter_ns() - start  # (this timer's own cost too: not the caller's)

        return wrapper

    return timed


def _timer_cost() -> float:
    """ns one wrapper adds to a call beyond the time it counts (measured on a function that does nothing)."""

    def nothing() -> None:
        return None

    spent: collections.Counter[str] = collections.Counter()
    wrapped = _timer(spent, collections.Counter(), [0])(nothing, "nothing")
    n = 200_000
    t0 = time.perf_counter_ns()
    for _ in range(n):
        nothing()
    t1 = time.perf_counter_ns()
    for _ in range(n):
        wrapped()
    return max(0.0, ((time.perf_counter_ns() - t1) - (t1 - t0) - spent["nothing"]) / n)


def profile(n: int, preset: str, duration: float, spin: bool = False) -> int:
    """Print the per-session, per-tick cost of the loop and where it goes (module docstring);
    with ``spin``, the loop spins until each tick instead of sleeping (what the sleep costs the
    tick: caches and clock cooled; the server sleeps)."""
    from server.realtime import lockstep
    from server.realtime.prefault import thread_faults
    from server.runs.recorder import RunStore
    from server.sessions.manager import SessionManager
    from server.settings import Settings
    from server.streaming.queue import Close

    scratch = tempfile.TemporaryDirectory(prefix="iwip-profile-")
    settings = Settings(
        max_sessions=n + 2,
        default_session=False,
        max_run_time=duration + 600,
        runlib_path=os.path.join(scratch.name, "runs.sqlite"),
    )
    spent: collections.Counter[str] = collections.Counter()
    calls: collections.Counter[str] = collections.Counter()
    targets = _targets()
    originals = [(owner, name, getattr(owner, name)) for owner, name, _ in targets]
    timed = _timer(spent, calls, [0])

    async def run_half(manager: SessionManager, subs: list[Any], seconds: float) -> tuple[int, float, int]:
        """(ticks, the loop's CPU s, its page faults) of ``seconds`` of ticks."""
        period = 1.0 / settings.tick_hz
        ticks, cpu = 0, 0.0
        faults = thread_faults()
        end = time.monotonic() + seconds
        next_t = time.monotonic()
        while time.monotonic() < end:
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0 and spin:
                while time.monotonic() < next_t:
                    pass
                await asyncio.sleep(0)
            elif delay > 0:
                await asyncio.sleep(delay)
            c0 = time.thread_time()
            manager.tick_all()
            for sub in subs:  # (as the server's sender: take, and after a send take again)
                sent = False
                while (item := sub.take(sent)) is not None:
                    assert not isinstance(item, Close)
                    sent = True
            cpu += time.thread_time() - c0
            ticks += 1
        return ticks, cpu, thread_faults() - faults

    Half = tuple[int, float, int]

    async def main() -> tuple[Half, Half, Half, float]:
        lockstep.warm()  # (as the server's start does: compiled, or loaded from numba's cache, first)
        runs = RunStore(settings)
        manager = SessionManager(settings, runs=runs)
        try:
            loop = asyncio.get_running_loop()
            view = page_view()
            mine = [manager.create(preset=preset, start=True) for _ in range(n)]
            subs = [s.subscribe(loop, False, view)[0] for s in mine]
            plain = await run_half(manager, subs, duration / 2)
            settings.lockstep = False  # the same half with every session's own tick, for the ratio
            own = await run_half(manager, subs, duration / 2)
            settings.lockstep = True
            for (owner, name, label), (_, _, inner) in zip(targets, originals, strict=True):
                setattr(owner, name, timed(inner, label))
            for session in mine:  # (the frames' plans made again: they hold the clients' offers, now timed)
                with session.lock:
                    session._replan()
            try:
                timed_half = await run_half(manager, subs, duration / 2)
            finally:
                for owner, name, inner in originals:
                    setattr(owner, name, inner)
            behind = max(0.0, 1.5 * duration - min(s.sim.t for s in mine))
            return plain, own, timed_half, behind
        finally:
            runs.close()

    try:
        (ticks, cpu, plain_faults), (ticks_own, cpu_own, _), (ticks2, cpu2, _), behind = asyncio.run(main())
    finally:
        scratch.cleanup()
    per, per2 = ticks * n, ticks2 * n
    cost = _timer_cost()
    print(
        f"iwip-lab bench --classroom {n} --preset {preset} --profile{' --spin' if spin else ''}: {n} sessions, "
        f"{ticks + ticks_own + ticks2} ticks in {1.5 * duration:g} s (load average {os.getloadavg()[0]:.2f})"
    )
    print(
        f"  per session and tick: {cpu / per * 1e6:.1f} us of CPU in all, not instrumented "
        f"({cpu / (duration / 2) * 100:.0f} % of one core for the {n}), "
        f"{plain_faults / per:.2f} page faults (server/realtime/prefault.py)"
    )
    own_us = cpu_own / (ticks_own * n) * 1e6
    print(
        f"  with every session's own tick instead (IWIP_LOCKSTEP=0, the next half): {own_us:.1f} us, "
        f"{own_us / (cpu / per * 1e6):.2f}x the lockstep's"
    )
    print(f"  where it goes (instrumented: {cpu2 / per2 * 1e6:.1f} us, each timer's {cost:.0f} ns taken off):")
    parts = 0.0
    for label in dict.fromkeys(label for _, _, label in targets):  # (a label may time several calls)
        net = spent[label] / per2 / 1e3
        parts += net
        if calls[label]:
            print(f"    {label:44s} {net:6.1f} us")
    rest = cpu2 / per2 * 1e6 - parts - sum(calls.values()) / per2 * cost / 1e3
    print(f"    {'the rest (the loop, the senders)':44s} {max(0.0, rest):6.1f} us")
    stepping = spent[targets[0][2]] / per2 / 1e3  # (lockstep call 1: the simulated steps, their metrics, falls)
    print(f"  beyond the steps' call (all but lockstep call 1): {cpu2 / per2 * 1e6 - stepping:.1f} us")
    print(f"  slowest session {behind:.2f} s of simulation behind the wall clock at the end")
    return 0
