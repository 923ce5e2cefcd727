"""The lab processes of ``serve --workers``: started, restarted within a budget when one dies, stopped.

Each worker runs in its own process group, so a worker that dies (a bug, the OOM killer,
``kill -9``) leaves no children behind: the group is killed before the fresh process for
the same tag starts on the same port with the same environment (its peers' URLs and the
routing by id stay valid). At most ``IWIP_WORKER_RESTARTS`` restarts per worker within
``IWIP_WORKER_RESTART_WINDOW`` s; the next death stops the lab, saying why.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from server.front import handoff
from server.view3d.unix_dir import private_dir

START_TIMEOUT = 180.0  # s a worker may take to answer /api/health (a first start compiles the kernel)
POLL = 0.2  # s between looks at a process (exited? answering?)


@dataclass
class Worker:
    """One lab process: its tag, loopback port, process, whether it answers requests (``up``)
    and its handoff socket's path (``server/front/handoff.py``; None: its WebSockets are piped)."""

    tag: str
    port: int
    proc: subprocess.Popen[bytes] | None = None
    up: bool = False
    handoff: str | None = None

    def exited(self) -> bool:
        """The process has ended (reaps it when it has)."""
        return self.proc is not None and self.proc.poll() is not None


class RestartBudget:
    """At most ``limit`` restarts within any ``window`` s (``clock``: monotonic seconds)."""

    def __init__(self, limit: int, window: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.limit = limit
        self.window = window
        self.clock = clock
        self._times: deque[float] = deque()

    def take(self) -> bool:
        """Count one restart now and say True, or say False when the budget is spent."""
        now = self.clock()
        while self._times and now - self._times[0] >= self.window:
            self._times.popleft()
        if len(self._times) >= self.limit:
            return False
        self._times.append(now)
        return True

    def used(self) -> int:
        """Restarts counted within the current window."""
        return len(self._times)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def worker_env(index: int, workers: Sequence[Worker], token: str | None, base: Mapping[str, str]) -> dict[str, str]:
    """The environment of worker ``index``: its tag, the home, its peers and the token."""
    me = workers[index]
    env = {k: v for k, v in base.items() if k not in ("IWIP_TOKEN", "IWIP_PEERS")}
    env.update(
        IWIP_WORKER_ID=me.tag,
        IWIP_HOME_WORKER=workers[0].tag,
        IWIP_DEFAULT_SESSION="true" if index == 0 else "false",
        IWIP_PEERS=json.dumps({w.tag: f"http://127.0.0.1:{w.port}" for w in workers if w is not me}),
        IWIP_PARENT_PID=str(os.getpid()),  # the worker stops when the front is gone (follow_parent)
    )
    if token:
        env["IWIP_TOKEN"] = token
    env.pop("IWIP_HANDOFF_SOCKET", None)
    if me.handoff is not None:
        env["IWIP_HANDOFF_SOCKET"] = me.handoff
    return env


PARENT_POLL = 0.5  # s between a worker's looks at whether its front is alive (follow_parent)
ORPHANED = threading.Event()
"""Set in a worker whose front went away (:func:`follow_parent`): its stop keeps the runs to restore."""


def follow_parent(parent_pid: int, period: float = PARENT_POLL) -> threading.Thread:
    """In a worker: SIGTERM this process within ``period`` s once its front, process
    ``parent_pid``, is gone, even killed with SIGKILL, so no worker outlives its lab. The stop
    is clean (streams closed) but, the front having died rather than been stopped, every
    session's rows are handed to the run library and its run left recording, not archived
    (:data:`ORPHANED`), so a front started again (by systemd: ``deploy/systemd``) gives the
    sessions back (``server/runs/restore.py``). A daemon thread that only reads ``os.getppid()``."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(period)
        ORPHANED.set()
        os.kill(os.getpid(), signal.SIGTERM)

    thread = threading.Thread(target=watch, name="iwip-follow-parent", daemon=True)
    thread.start()
    return thread


def lab_command(port: int) -> list[str]:
    """The command of one lab process on ``127.0.0.1:port``."""
    cmd = [sys.executable, "-m", "iwip_lab.cli.main", "serve", "--workers", "1", "--host", "127.0.0.1"]
    return [*cmd, "--port", str(port)]


def spawn(command: Sequence[str], env: Mapping[str, str]) -> subprocess.Popen[bytes]:
    """Start one worker in a process group of its own (so its children can be ended with it)."""
    return subprocess.Popen(list(command), env=dict(env), stdout=subprocess.DEVNULL, process_group=0)


def kill_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL whatever is left of ``proc``'s process group (the children of a worker that died)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)


def _health_headers(token: str | None) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"} if token else {}


def start_workers(n: int, token: str | None) -> list[Worker]:
    """Start ``n`` lab processes on free loopback ports, each with its handoff socket in a
    private folder (``server/front/handoff.py``), and wait until each answers."""
    folder = private_dir(handoff.FOLDER_PREFIX, f"w{n}.sock") if handoff.SUPPORTED else None
    workers = [Worker(f"w{i}", free_port()) for i in range(n)]
    for w in workers:
        w.handoff = os.path.join(folder, f"{w.tag}.sock") if folder is not None else None
    for i, w in enumerate(workers):
        w.proc = spawn(lab_command(w.port), worker_env(i, workers, token, os.environ))
    deadline = time.monotonic() + START_TIMEOUT
    for w in workers:
        while True:
            try:
                req = urllib.request.Request(f"http://127.0.0.1:{w.port}/api/health", headers=_health_headers(token))
                with urllib.request.urlopen(req, timeout=5) as resp:
                    resp.read()
                w.up = True
                break
            except OSError:
                assert w.proc is not None
                if w.proc.poll() is not None or time.monotonic() > deadline:
                    stop_workers(workers)
                    raise RuntimeError(f"worker {w.tag} did not start (exit status {w.proc.poll()})") from None
                time.sleep(POLL)
    return workers


def stop_workers(workers: Sequence[Worker], timeout: float = 10.0) -> None:
    """SIGTERM every worker (each closes its streams the documented way), then wait; kill the
    late; then end anything left in their process groups."""
    for w in workers:
        w.up = False
        if w.proc is not None and w.proc.poll() is None:
            w.proc.send_signal(signal.SIGTERM)
    end = time.monotonic() + timeout
    for w in workers:
        if w.proc is None:
            continue
        try:
            w.proc.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            w.proc.kill()
            w.proc.wait()
        kill_group(w.proc)
    for w in workers:  # (a worker removes its socket's file; one killed leaves it)
        if w.handoff is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(w.handoff)
            with contextlib.suppress(OSError):  # (the folder, once empty)
                os.rmdir(os.path.dirname(w.handoff))


def describe_status(status: int) -> str:
    """``-9 (SIGKILL)`` for a signal, else the number."""
    if status < 0:
        with contextlib.suppress(ValueError):
            return f"{status} ({signal.Signals(-status).name})"
    return str(status)


async def answers(port: int, token: str | None, timeout: float = 5.0) -> bool:
    """``GET /api/health`` on ``127.0.0.1:port`` answers 200 (without blocking the event loop)."""
    auth = "".join(f"{k}: {v}\r\n" for k, v in _health_headers(token).items())
    head = f"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n{auth}Connection: close\r\n\r\n"
    writer = None
    try:
        reader, writer = await asyncio.wait_for(asyncio.open_connection("127.0.0.1", port), timeout)
        writer.write(head.encode("latin-1"))
        line = await asyncio.wait_for(reader.readline(), timeout)
        return line.split(b" ")[1:2] == [b"200"]
    except (OSError, TimeoutError):
        return False
    finally:
        if writer is not None:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()


@dataclass
class Supervisor:
    """Restarts the workers that die (see the module docstring); ``command``: a port's lab command."""

    workers: list[Worker]
    token: str | None
    restarts: int = 5
    window: float = 60.0
    env: Mapping[str, str] = field(default_factory=lambda: dict(os.environ))
    command: Callable[[int], list[str]] = lab_command
    clock: Callable[[], float] = time.monotonic
    start_timeout: float = START_TIMEOUT
    stopping: bool = False
    _budgets: dict[str, RestartBudget] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._budgets = {w.tag: RestartBudget(self.restarts, self.window, self.clock) for w in self.workers}

    async def run(self) -> str:
        """Keep every worker running; returns why the lab must stop once one exhausts its budget."""
        tasks = [asyncio.ensure_future(self._keep(i)) for i in range(len(self.workers))]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            return next(iter(done)).result()
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _keep(self, index: int) -> str:
        w = self.workers[index]
        budget = self._budgets[w.tag]
        while True:
            while not w.exited():
                await asyncio.sleep(POLL)
            assert w.proc is not None
            w.up = False
            kill_group(w.proc)  # its job pool and other children go with it
            status = describe_status(w.proc.returncode)
            who = f"worker {w.tag} (pid {w.proc.pid}, port {w.port}) exited with status {status}"
            if self.stopping:
                return f"{who} while the lab was stopping"
            if not budget.take():
                return (
                    f"{who}, after {budget.used()} restarts within {self.window:g} s"
                    f" (IWIP_WORKER_RESTARTS={self.restarts}, IWIP_WORKER_RESTART_WINDOW={self.window:g})"
                )
            print(
                f"lab: {who}; its sessions come back with it, paused at their last checkpoint (server/runs/restore.py;"
                f" without a run library they are gone); restarting it (restart {budget.used()} of {self.restarts}"
                f" within {self.window:g} s)",
                file=sys.stderr,
                flush=True,
            )
            w.proc = spawn(self.command(w.port), worker_env(index, self.workers, self.token, self.env))
            deadline = self.clock() + self.start_timeout
            while not w.exited():
                if await answers(w.port, self.token):
                    w.up = True
                    print(f"lab: worker {w.tag} is back (pid {w.proc.pid}, port {w.port})", file=sys.stderr, flush=True)
                    break
                if self.clock() > deadline:
                    print(f"lab: worker {w.tag} did not answer within {self.start_timeout:g} s", file=sys.stderr)
                    w.proc.kill()
                    break
                await asyncio.sleep(POLL)
