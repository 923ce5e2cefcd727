"""Connection handoff: the front passes a WebSocket's socket to its worker, which then serves it alone.

The routing front (``server/front/workers_front.py``) reads a request's head to pick its worker. A
WebSocket piped through the front has every frame read and written again by the front for
its whole life (about 4 % of a core for a class of 30 on this machine, a quarter of the
lab's). Instead, once it has the head of an upgrade, the front sends the client's socket
(``SCM_RIGHTS``) with the head to the worker's *handoff socket*, a Unix ``SOCK_SEQPACKET``
socket in a private folder (mode 0700, made by the front; its path in the worker's
``IWIP_HANDOFF_SOCKET``). The worker adopts the connection as if its uvicorn had accepted it
(:meth:`server.sessions.shutdown.LabServer.adopt`: uvicorn's own protocol, the head fed to it, so the
token, Host and Origin checks are the same) and answers one byte; the front then closes its
copy of the socket and holds nothing of the connection. The answer decides (:func:`offer`):

- :data:`HANDED`: the worker has it;
- :data:`REFUSED` (the worker stopping, no handoff socket, nothing sent yet): the front
  pipes the connection as before;
- :data:`LOST` (sent, then no answer within :data:`TIMEOUT`): the front closes its copy and
  never pipes it, so no connection is ever served by both; the worker serves it if it adopts it.

Linux and other systems with ``SCM_RIGHTS`` only (:data:`SUPPORTED`); elsewhere every offer is refused.
"""

from __future__ import annotations

import array
import asyncio
import contextlib
import enum
import logging
import os
import socket
import threading
from collections.abc import Callable, Coroutine
from typing import Any

from sim_core.engine.os_thread import name_os_thread

log = logging.getLogger("iwip.server")

SUPPORTED = hasattr(socket, "SCM_RIGHTS") and hasattr(socket, "SOCK_SEQPACKET") and hasattr(socket, "AF_UNIX")
TIMEOUT = 2.0  # s the front waits for the worker's answer, and the worker for a sender's message
MAX_HEAD = 65536  # bytes of a request head at most: what the front reads, and a handoff carries
MAX_MESSAGE = MAX_HEAD + 1  # a handoff's receive buffer: one byte more, to see a longer message
ACK, NACK = b"\x01", b"\x00"
FOLDER_PREFIX = "iwip-handoff-"  # the front's private folder of its workers' handoff sockets


class Outcome(enum.Enum):
    """What became of an offered connection (module docstring)."""

    HANDED = "handed"
    REFUSED = "refused"
    LOST = "lost"


HANDED, REFUSED, LOST = Outcome.HANDED, Outcome.REFUSED, Outcome.LOST


async def offer(path: str, fd: int, head: bytes, timeout: float = TIMEOUT) -> Outcome:
    """In the front: hand the connection on ``fd``, whose request ``head`` was read from it and
    nothing more, to the worker listening at ``path`` (the caller keeps ``fd`` and closes it
    unless the outcome is :data:`REFUSED`)."""
    if not SUPPORTED or len(head) > MAX_HEAD:
        return REFUSED
    loop = asyncio.get_running_loop()
    with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as channel:
        channel.setblocking(False)
        try:
            await asyncio.wait_for(loop.sock_connect(channel, path), timeout)
            # (one message of at most MAX_MESSAGE bytes: it fits the socket's buffer, so this does not block)
            channel.sendmsg([head], [(socket.SOL_SOCKET, socket.SCM_RIGHTS, array.array("i", [fd]))])
        except (OSError, TimeoutError):
            return REFUSED
        try:
            answer = await asyncio.wait_for(loop.sock_recv(channel, 1), timeout)
        except (OSError, TimeoutError):
            return LOST
    return HANDED if answer == ACK else REFUSED if answer == NACK else LOST


Adopt = Callable[[socket.socket, bytes], Coroutine[Any, Any, bool]]


class Listener:
    """In a worker: the handoff socket at ``path``, served by a daemon thread that gives each
    received connection to ``adopt(sock, head)`` on ``loop`` and answers its outcome (no
    answer when the adoption fails or takes over ``timeout`` s)."""

    def __init__(self, path: str, loop: asyncio.AbstractEventLoop, adopt: Adopt, timeout: float = TIMEOUT) -> None:
        self.path = path
        self._loop = loop
        self._adopt = adopt
        self._timeout = timeout
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)  # (a restarted worker's stale socket)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._sock.bind(path)
        os.chmod(path, 0o600)
        self._sock.listen(64)
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name="iwip-handoff", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        name_os_thread()
        while not self._closed:
            try:
                channel, _ = self._sock.accept()
            except OSError:  # closed
                return
            with channel:
                try:
                    answer = self._receive(channel)
                    if answer is not None:
                        channel.send(answer)
                except OSError as exc:
                    log.warning("a handed-off connection failed: %s", exc)

    def _receive(self, channel: socket.socket) -> bytes | None:
        """The answer to one sender: its connection adopted (:data:`ACK`), or closed here
        (:data:`NACK`); None (no answer: the sender sees the connection lost) when the loop's
        adoption failed or is late, as the loop may hold the socket by then."""
        channel.settimeout(self._timeout)
        head, fds, flags, _ = socket.recv_fds(channel, MAX_MESSAGE, 1)
        sock = None
        if len(fds) == 1 and not flags & (socket.MSG_TRUNC | socket.MSG_CTRUNC) and head and not self._closed:
            with contextlib.suppress(OSError):  # (not a socket: refused)
                sock = socket.socket(fileno=fds[0])
        if sock is None:
            for fd in fds:
                os.close(fd)
            return NACK
        sock.setblocking(False)
        future = asyncio.run_coroutine_threadsafe(self._adopt(sock, head), self._loop)
        try:
            adopted = future.result(self._timeout)
        except Exception:  # (failed or late: the loop may hold the socket, so it is not closed here)
            log.exception("adopting a handed-off connection failed")
            return None
        if not adopted:
            sock.close()
        return ACK if adopted else NACK

    def close(self) -> None:
        """Stop accepting and remove the socket's file, and its folder once empty when it is the
        front's private one (a front killed with SIGKILL leaves it to its workers); connections
        already adopted go on."""
        self._closed = True
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        folder = os.path.dirname(self.path)
        if os.path.basename(folder).startswith(FOLDER_PREFIX):
            with contextlib.suppress(OSError):  # (not empty: another worker's socket is still there)
                os.rmdir(folder)
