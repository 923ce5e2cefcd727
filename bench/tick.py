"""``./lab bench classroom N --profile``: where one loop tick's time goes, per session.

In this process and without a server: N running sessions of a preset in a session manager
with a run library (in a scratch folder, as the server has), one subscriber each reading
the page's view (binary frames of the plotted columns), the loop ticking at ``tick_hz`` in
real time and every client's frame taken and rendered after each tick (``Subscriber.take``, as
the server's sender does, without its wait and send).

After a second of warm-up (not counted), two spans of half ``duration`` each. The first is not instrumented: its CPU time per session
and tick is the figure. The second wraps the parts of a tick in timers (``perf_counter_ns``;
their own cost, measured, is taken off, and a part's figure leaves out the timed parts it
calls) and says where the time goes: the session's tick in Python (pacing, the tick's
numbers), the log's room, the compiled kernel's steps and ``Simulation.step`` around them,
the running metrics, the fallen detector, the run library's checkpoints, publishing, the
batch (``SessionCore.flush``), the status (``SessionCore.status_snapshot``: no Status dict is
made for a binary client), the frame's encoding with its status block (once per view),
queueing, rendering a client's frame (its seq and missed stamped), and the rest (the loop,
the clients' senders: ``Subscriber.take`` but its stamp).
"""

from __future__ import annotations

import asyncio
import collections
import os
import tempfile
import time
from collections.abc import Callable
from typing import Any

from bench.page import page_view
from server.realtime.schedule import tick_all


def _targets() -> list[tuple[Any, str, str]]:
    """(owner, attribute, label) of the timed calls."""
    from server.realtime import session_loop
    from server.runs import recorder
    from server.sessions import core, fallen, live_metrics
    from server.streaming import queue as stream
    from sim_core.engine import simulation

    return [
        (simulation, "run_steps", "the compiled kernel (the steps)"),
        (session_loop.SessionLoop, "tick", "the tick in Python (pacing, numbers)"),
        (session_loop.SessionLoop, "room", "the log's room"),
        (simulation.Simulation, "step", "Simulation.step around the kernel"),
        (live_metrics.RunningMetrics, "update", "running metrics"),
        (fallen.FallenDetector, "update", "fallen detector"),
        (recorder.SessionRecorder, "checkpoint", "run library checkpoints (rows to its writer)"),
        (session_loop.SessionLoop, "_publish", "publishing (checkpoint, batch due?)"),
        (core.SessionCore, "flush", "the batch (without the below)"),
        (core.SessionCore, "status_snapshot", "status (numbers only: no dict)"),
        (stream.Batch, "encode", "encoding (once per view)"),
        (stream.Subscriber, "offer", "queueing to the client"),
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

    async def run_half(manager: SessionManager, subs: list[Any], seconds: float) -> tuple[int, float]:
        """(ticks, the loop's CPU s) of ``seconds`` of ticks."""
        period = 1.0 / settings.tick_hz
        ticks, cpu = 0, 0.0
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
            tick_all(manager)
            for sub in subs:  # (as the server's sender: take, and after a send take again)
                sent = False
                while (item := sub.take(sent)) is not None:
                    assert not isinstance(item, Close)
                    sent = True
            cpu += time.thread_time() - c0
            ticks += 1
        return ticks, cpu

    Half = tuple[int, float]

    async def main() -> tuple[Half, Half, float]:
        runs = RunStore(settings)
        manager = SessionManager(settings, runs=runs)
        try:
            loop = asyncio.get_running_loop()
            view = page_view()
            mine = [manager.create(preset=preset, start=True) for _ in range(n)]
            subs = [s.subscribe(loop, False, view)[0] for s in mine]
            await run_half(manager, subs, 1.0)  # (warm: numba's compiled calls loaded, the first batches made)
            plain = await run_half(manager, subs, duration / 2)
            for (owner, name, label), (_, _, inner) in zip(targets, originals, strict=True):
                setattr(owner, name, timed(inner, label))
            try:
                timed_half = await run_half(manager, subs, duration / 2)
            finally:
                for owner, name, inner in originals:
                    setattr(owner, name, inner)
            behind = max(0.0, duration - min(s.sim.t for s in mine))
            return plain, timed_half, behind
        finally:
            runs.close()

    try:
        (ticks, cpu), (ticks2, cpu2), behind = asyncio.run(main())
    finally:
        scratch.cleanup()
    label = f"{n} --preset {preset} --profile{' --spin' if spin else ''}"
    _report(label, n, duration, (ticks, cpu), (ticks2, cpu2), spent, calls, [t[2] for t in targets])
    print(f"  slowest session {behind:.2f} s of simulation behind the wall clock at the end")
    return 0


def _report(
    label: str,
    n: int,
    duration: float,
    plain: tuple[int, float],
    timed: tuple[int, float],
    spent: collections.Counter[str],
    calls: collections.Counter[str],
    labels: list[str],
) -> None:
    """Print the figures of the plain and the timed spans (ticks, loop CPU s) of ``n`` sessions."""
    (ticks, cpu), (ticks2, cpu2) = plain, timed
    per, per2 = ticks * n, ticks2 * n
    cost = _timer_cost()
    print(
        f"./lab bench classroom {label}: {n} sessions, "
        f"{ticks + ticks2} ticks in {duration:g} s (load average {os.getloadavg()[0]:.2f})"
    )
    print(
        f"  per session and tick: {cpu / per * 1e6:.1f} us of CPU in all, not instrumented "
        f"({cpu / (duration / 2) * 100:.0f} % of one core for the {n})"
    )
    print(f"  where it goes (instrumented: {cpu2 / per2 * 1e6:.1f} us, each timer's {cost:.0f} ns taken off):")
    parts = 0.0
    for name in dict.fromkeys(labels):  # (a label may time several calls)
        net = spent[name] / per2 / 1e3
        parts += net
        if calls[name]:
            print(f"    {name:44s} {net:6.1f} us")
    rest = cpu2 / per2 * 1e6 - parts - sum(calls.values()) / per2 * cost / 1e3
    print(f"    {'the rest (the loop, the senders)':44s} {max(0.0, rest):6.1f} us")
    stepping = spent[labels[0]] / per2 / 1e3  # (the compiled kernel: the simulated steps)
    print(f"  beyond the kernel's steps: {cpu2 / per2 * 1e6 - stepping:.1f} us")
