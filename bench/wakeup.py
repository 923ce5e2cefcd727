"""``./lab bench wakeup``: a loop tick's CPU after a sleep and kept busy, and this machine's floors.

The server's loop sleeps between its ticks (``tick_hz``, 60 Hz). On a machine whose idle core
is given to other work (a virtual machine's halted vCPU, another process), the tick after a
sleep finds the caches and TLBs cold, and pays for refilling them in CPU time whatever it
does. This bench tells that cost apart from the lab's work, all in this process, in thread
CPU time (``time.thread_time``), medians over the ticks of every repeat:

1. **the floor**: an empty loop of the server's kind (uvloop, which uvicorn picks; and
   asyncio's own) that only sleeps to its next tick: CPU per wakeup; and ``time.sleep`` alone
   after 1 ms, a tick and 100 ms idle (a wakeup that costs more the longer the thread was
   idle is paying for what the idle time evicted, not for the call);
2. **the steps**: one session's tick of simulated steps (``round(tick period / dt)`` steps)
   in the compiled kernel, the core kept busy;
3. **the tick**: ``server.realtime.schedule.tick_all`` for N running sessions of the preset with a run
   library and no client (each session's tick, the batch's and checkpoints' rules), after
   sleeping to the tick as the server does, and after spinning to it (the core kept busy, so
   the caches stay warm), for N = 1, 4, 16 and 32; with a least-squares line through each,
   whose intercept is a tick's fixed cost and whose slope is each session's;
4. **the transport's floor**: a bare Starlette WebSocket route under uvicorn (the lab's
   protocol: uvicorn's default, no deflate), in a child process, one task sending a frame of
   the page view's size (taken from the lab) to each of 16 clients (another child, niced) at
   ``stream_hz``: its loop thread's CPU per frame sent, the sends alone and all of it.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from server.realtime.schedule import tick_all

SIZES = (1, 4, 16, 32)  # sessions in the ticked manager
TICKS = 120  # ticks per measurement (2 s at 60 Hz)
REPEATS = 3  # measurements per size and mode, alternating the modes
CLIENTS = 16  # the transport floor's clients (a class of 30 on two workers: 15 each)
SEND_SECONDS = 20.0  # s the transport floor is measured, after its clients connect
CONNECT_TIMEOUT = 30.0  # s the transport floor's server waits for its clients


def _floor(period: float) -> tuple[float, float]:
    """Median thread CPU (us) per wakeup of an empty loop, one that only sleeps to its next
    tick: uvloop's, asyncio's."""
    import uvloop

    def wakeups(run: Callable[[Any], list[tuple[float, float]]]) -> float:
        return statistics.median(w for _ in range(REPEATS) for w, _ in run(_ticks(_nothing, period, TICKS, spin=False)))

    return wakeups(uvloop.run) * 1e6, wakeups(asyncio.run) * 1e6


def _nothing() -> None:
    """An empty loop's tick."""


def _sleep_us(gap: float, count: int) -> float:
    """Median thread CPU (us) of ``time.sleep(gap)``: what waking costs after ``gap`` s idle."""
    slept = []
    for _ in range(count):
        c0 = time.thread_time()
        time.sleep(gap)
        slept.append(time.thread_time() - c0)
    return statistics.median(slept) * 1e6


def _steps_us(preset: str, steps: int) -> float:
    """Median thread CPU (us) of ``steps`` simulated steps of one session in the compiled
    kernel, hot: calls of 100 ticks' steps each (so ``Simulation.step``'s Python is spread thin),
    into log pages written before (so the figure is the kernel's, not the first touch of new pages)."""
    from server.sessions.scenario import build_simulation

    sim = build_simulation(preset)
    sim.step(steps)  # (compiled or loaded from numba's cache)
    rows = 31 * 100 * steps
    first = sim.reserve(rows)
    sim.kernel_arrays()[-1][first : first + rows] = 0.0  # (the rows to come: their pages mapped now)
    spent = []
    for _ in range(30):
        c0 = time.thread_time()
        sim.step(100 * steps)
        spent.append((time.thread_time() - c0) / 100)
    return statistics.median(spent) * 1e6


async def _ticks(tick: Callable[[], None], period: float, ticks: int, spin: bool) -> list[tuple[float, float]]:
    """Thread CPU (s) of each of ``ticks`` waits to the next tick (a sleep as the server's
    loop, or a spin) and of the call of ``tick`` after it, on the server's schedule."""
    spent, next_t = [], time.perf_counter()
    for _ in range(ticks):
        next_t += period
        c0 = time.thread_time()
        if spin:
            while time.perf_counter() < next_t:
                pass
        else:
            await asyncio.sleep(max(0.0, next_t - time.perf_counter()))
        c1 = time.thread_time()
        tick()
        spent.append((c1 - c0, time.thread_time() - c1))
    return spent


def _tick_us(preset: str, n: int, period: float) -> tuple[float, float, int]:
    """Median thread CPU (us) of a tick of ``n`` running sessions: after a sleep, kept busy;
    and the size (B) of a page view's binary frame of the first session."""
    import uvloop

    from server.runs.recorder import RunStore
    from server.sessions.manager import SessionManager
    from server.settings import Settings

    with tempfile.TemporaryDirectory(prefix="iwip-wakeup-") as scratch:
        settings = Settings(max_sessions=n + 1, default_session=False, runlib_path=os.path.join(scratch, "runs.sqlite"))
        runs = RunStore(settings)
        try:
            manager = SessionManager(settings, runs=runs)
            first, *_ = [manager.create(preset=preset, start=True) for _ in range(n)]
            frame = uvloop.run(_page_frame(first, lambda: tick_all(manager), period))
            uvloop.run(_ticks(lambda: tick_all(manager), period, TICKS // 4, spin=False))  # (settled first)
            cold: list[float] = []
            hot: list[float] = []
            for _ in range(REPEATS):
                cold += [t for _, t in uvloop.run(_ticks(lambda: tick_all(manager), period, TICKS, spin=False))]
                hot += [t for _, t in uvloop.run(_ticks(lambda: tick_all(manager), period, TICKS, spin=True))]
        finally:
            runs.close()
    return statistics.median(cold) * 1e6, statistics.median(hot) * 1e6, frame


async def _page_frame(session: Any, tick: Callable[[], None], period: float) -> int:
    """Bytes of the largest binary frame a page-view client of ``session`` takes in 30 ticks
    (the first batches after it joins are shorter); then it leaves."""
    from bench.page import page_view

    sub = session.subscribe(asyncio.get_running_loop(), False, page_view())[0]
    largest = 0
    try:
        for _ in range(30):
            await asyncio.sleep(period)
            tick()
            while (item := sub.take(False)) is not None:
                if isinstance(item, bytes):  # (a binary batch)
                    largest = max(largest, len(item))
    finally:
        session.unsubscribe(sub)
    if not largest:
        raise RuntimeError("no binary frame in 30 ticks")
    return largest


def bare_server(n: int, frame_bytes: int, rate: float, seconds: float) -> None:
    """The transport floor's server (child process): prints its port, then, ``seconds`` after
    ``n`` clients have connected, one JSON line: us of its loop thread's CPU per frame, for
    the sends and in all."""
    import uvicorn
    from starlette.applications import Starlette
    from starlette.routing import WebSocketRoute
    from starlette.websockets import WebSocket

    frame = os.urandom(frame_bytes)
    clients: list[WebSocket] = []
    done = asyncio.Event()

    async def route(websocket: WebSocket) -> None:
        await websocket.accept()
        clients.append(websocket)
        await done.wait()

    async def broadcast() -> None:
        waited = time.perf_counter() + CONNECT_TIMEOUT
        while len(clients) < n:
            if time.perf_counter() > waited:
                print(
                    json.dumps({"error": f"{len(clients)} of {n} clients connected in {CONNECT_TIMEOUT:g} s"}),
                    flush=True,
                )
                done.set()
                server.should_exit = True
                return
            await asyncio.sleep(0.05)
        sends: list[float] = []
        period, next_t = 1.0 / rate, time.perf_counter()
        for phase in ("settle", "measure"):
            start, end = time.thread_time(), time.perf_counter() + (1.0 if phase == "settle" else seconds)
            sends = []
            while time.perf_counter() < end:
                next_t += period
                await asyncio.sleep(max(0.0, next_t - time.perf_counter()))
                c0 = time.thread_time()
                for websocket in clients:
                    await websocket.send_bytes(frame)
                sends.append(time.thread_time() - c0)
        total = time.thread_time() - start
        figures = {"send": statistics.median(sends) / n * 1e6, "all": total / (len(sends) * n) * 1e6}
        print(json.dumps(figures), flush=True)
        done.set()
        server.should_exit = True

    app = Starlette(routes=[WebSocketRoute("/ws", route)])
    config = uvicorn.Config(app, log_level="warning", ws_per_message_deflate=False, lifespan="off")
    server = uvicorn.Server(config)
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    print(sock.getsockname()[1], flush=True)

    async def serve() -> None:
        task = asyncio.create_task(broadcast())
        await server.serve(sockets=[sock])
        task.cancel()

    asyncio.run(serve())


def bare_clients(port: int, n: int) -> None:
    """The transport floor's clients (child process, niced): ``n`` connections reading every frame."""
    import websockets

    os.nice(10)

    async def one() -> None:
        async with websockets.connect(f"ws://127.0.0.1:{port}/ws", max_size=None, compression=None) as ws:
            async for _ in ws:
                pass

    async def main() -> None:
        await asyncio.gather(*(one() for _ in range(n)))  # (a failed client fails the process, said on stderr)

    asyncio.run(main())


def _transport_floor(frame_bytes: int, rate: float) -> dict[str, Any]:
    """Run the bare server and its clients; their figures (``bare_server``)."""
    serving = "import sys; from bench.wakeup import bare_server as f; a = sys.argv; f(int(a[1]), int(a[2]), float(a[3]), float(a[4]))"
    reading = "import sys; from bench.wakeup import bare_clients as f; a = sys.argv; f(int(a[1]), int(a[2]))"
    args = [str(CLIENTS), str(frame_bytes), str(rate), str(SEND_SECONDS)]
    server = subprocess.Popen([sys.executable, "-c", serving, *args], stdout=subprocess.PIPE, text=True)
    clients = None
    try:
        assert server.stdout is not None
        port = server.stdout.readline().strip()
        if not port.isdigit():
            raise RuntimeError("the transport floor's bare server did not start (its error is above)")
        clients = subprocess.Popen([sys.executable, "-c", reading, port, str(CLIENTS)])
        figures: dict[str, Any] = json.loads(server.stdout.readline() or '{"error": "the bare server stopped"}')
        if "error" in figures:
            raise RuntimeError(f"the transport floor: {figures['error']}")
        return figures
    finally:
        for child in (clients, server):
            if child is not None:
                child.kill()
                child.wait()


def _line(sizes: tuple[int, ...], us: list[float]) -> tuple[float, float]:
    """(fixed us per tick, us per session): the least-squares line through (N, us)."""
    slope, fixed = np.polyfit(np.asarray(sizes, dtype=float), np.asarray(us), 1)
    return float(fixed), float(slope)


def main(preset: str) -> int:
    """Print the figures (module docstring); returns 0."""
    from server.sessions.scenario import build_simulation
    from server.settings import Settings

    period = 1.0 / Settings().tick_hz
    dt = build_simulation(preset).dt
    steps = max(1, round(period / dt))
    print(
        f"iwip-lab bench --wakeup: thread CPU of the server's loop at {1 / period:g} Hz, preset {preset} "
        f"(dt = {dt * 1e3:g} ms: {steps} steps a session and tick), no client; medians, "
        f"load average {os.getloadavg()[0]:.2f}",
        flush=True,
    )
    uv, plain = _floor(period)
    print(
        f"  floor, an empty loop waking every tick: {uv:.1f} us a wakeup with uvloop (the server's), "
        f"{plain:.1f} with asyncio's",
        flush=True,
    )
    slept = {gap: _sleep_us(gap, count) for gap, count in ((0.001, 1000), (period, REPEATS * TICKS), (0.1, 50))}
    print(
        "  time.sleep alone, CPU a wakeup by the time idle before it: "
        + ", ".join(f"{gap * 1e3:.3g} ms {us:.1f} us" for gap, us in slept.items()),
        flush=True,
    )
    print(
        f"  {steps} steps of one session in the compiled kernel, the core kept busy: {_steps_us(preset, steps):.1f} us"
    )
    print(f"  {'sessions':>8}  {'a tick after a sleep (as served)':>34}  {'the core kept busy (spin)':>26}")
    cold, hot, frame = [], [], 0
    for n in SIZES:
        c, h, frame = _tick_us(preset, n, period)
        cold.append(c)
        hot.append(h)
        print(f"  {n:8d}  {c:27.1f} us ({c / n:5.1f})  {h:19.1f} us ({h / n:5.1f})", flush=True)
    (cold_fixed, cold_slope), (hot_fixed, hot_slope) = _line(SIZES, cold), _line(SIZES, hot)
    print(
        f"  lines: after a sleep {cold_fixed:.1f} us a tick + {cold_slope:.1f} us a session; "
        f"kept busy {hot_fixed:.1f} us a tick + {hot_slope:.1f} us a session"
    )
    rate = Settings().stream_hz
    floor = _transport_floor(frame, rate)
    print(
        f"  transport floor, a bare Starlette WebSocket under uvicorn sending {frame} B frames (the page view's) "
        f"to {CLIENTS} clients at {rate:g} Hz: {floor['send']:.1f} us a frame in its sends, "
        f"{floor['all']:.1f} in all (its loop thread)"
    )
    print(f"  load average (1 min) {os.getloadavg()[0]:.2f} after ({os.cpu_count()} cores)")
    return 0
