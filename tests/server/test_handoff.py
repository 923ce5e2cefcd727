"""The connection handoff (server/front/handoff.py): a TCP connection passed from a front to a listener.

A real loopback connection is accepted by the "front" (this test), offered to a
:class:`Listener` whose adopter runs on an event loop in a thread; the client then talks to
whoever holds the connection. Checked against the client's own view of its connection.
"""

from __future__ import annotations

import asyncio
import os
import socket
import threading
import time
from collections.abc import Callable, Coroutine, Iterator
from pathlib import Path
from typing import Any, cast

import pytest

from server.front import handoff
from server.front.handoff import HANDED, LOST, REFUSED, Listener, offer

HEAD = b"GET /api/sessions/w1-x/stream HTTP/1.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\r\n"


@pytest.fixture
def loop() -> Iterator[asyncio.AbstractEventLoop]:
    """An event loop running in a thread (the worker's)."""
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    yield loop
    loop.call_soon_threadsafe(loop.stop)
    thread.join(5)
    loop.close()


def _connection() -> tuple[socket.socket, socket.socket]:
    """(client, accepted): a loopback TCP connection."""
    with socket.create_server(("127.0.0.1", 0)) as server:
        client = socket.create_connection(server.getsockname())
        accepted, _ = server.accept()
    client.settimeout(5)
    return client, accepted


def _offer(path: str, accepted: socket.socket, head: bytes = HEAD, timeout: float = 2.0) -> handoff.Outcome:
    return asyncio.run(offer(path, accepted.fileno(), head, timeout))


Adopt = Callable[[socket.socket, bytes], Coroutine[Any, Any, bool]]


def _listen(tmp_path: Path, loop: asyncio.AbstractEventLoop, adopt: Adopt, timeout: float = 2.0) -> Listener:
    return Listener(str(tmp_path / "w1.sock"), loop, adopt, timeout=timeout)


def test_the_handoff_is_there_on_this_platform() -> None:
    assert handoff.SUPPORTED  # (the lab's platform is Linux: without SCM_RIGHTS every WebSocket would be piped)


def test_a_handed_connection_is_served_by_the_listener_alone(tmp_path: Path, loop: asyncio.AbstractEventLoop) -> None:
    heads: list[bytes] = []
    serving: list[asyncio.Task[None]] = []

    async def adopt(sock: socket.socket, head: bytes) -> bool:
        heads.append(head)

        async def serve() -> None:  # (answers what the client sends next, on its own socket)
            reader, writer = await asyncio.open_connection(sock=sock)
            writer.write(b"adopted " + await reader.readexactly(4))
            await writer.drain()

        serving.append(asyncio.ensure_future(serve()))
        return True

    listener = _listen(tmp_path, loop, adopt)
    client, accepted = _connection()
    try:
        assert oct(os.stat(listener.path).st_mode & 0o777) == "0o600"
        assert _offer(listener.path, accepted) is HANDED
        accepted.close()  # the front's copy: the connection stays open, held by the listener's side
        assert heads == [HEAD]
        client.sendall(b"ping")
        assert client.recv(64) == b"adopted ping"
    finally:
        client.close()
        listener.close()
    assert not os.path.exists(listener.path)


def test_a_refusal_leaves_the_connection_to_the_front(tmp_path: Path, loop: asyncio.AbstractEventLoop) -> None:
    async def refuse(sock: socket.socket, head: bytes) -> bool:
        return False

    listener = _listen(tmp_path, loop, refuse)
    client, accepted = _connection()
    try:
        assert _offer(listener.path, accepted) is REFUSED
        assert _offer(str(tmp_path / "nobody.sock"), accepted) is REFUSED  # no listener there
        assert _offer(listener.path, accepted, head=b"x" * handoff.MAX_MESSAGE) is REFUSED  # never sent
        client.sendall(b"still the front's")
        accepted.settimeout(5)
        assert accepted.recv(64) == b"still the front's"  # the listener closed only its copy
        accepted.sendall(b"ok")
        assert client.recv(64) == b"ok"
    finally:
        client.close()
        accepted.close()
        listener.close()


def test_an_adoption_past_the_timeout_is_lost_and_the_front_lets_go(
    tmp_path: Path, loop: asyncio.AbstractEventLoop
) -> None:
    late = threading.Event()

    async def slow(sock: socket.socket, head: bytes) -> bool:
        await asyncio.sleep(0.6)
        late.set()
        sock.close()
        return True

    listener = _listen(tmp_path, loop, slow, timeout=0.2)
    client, accepted = _connection()
    try:
        t0 = time.monotonic()
        assert _offer(listener.path, accepted, timeout=5.0) is LOST  # the listener gave no answer
        assert time.monotonic() - t0 < 2.0
        accepted.close()  # (the front's part when lost: its copy closed, never piped)
        assert late.wait(5)
        assert client.recv(64) == b""  # the last holder closed it: the client sees the end
    finally:
        client.close()
        listener.close()


def test_a_descriptor_that_is_no_socket_is_refused_and_closed(tmp_path: Path, loop: asyncio.AbstractEventLoop) -> None:
    adopted: list[bytes] = []

    async def adopt(sock: socket.socket, head: bytes) -> bool:
        adopted.append(head)
        return True

    listener = _listen(tmp_path, loop, adopt)
    read_end, write_end = os.pipe()
    try:
        assert asyncio.run(offer(listener.path, write_end, HEAD)) is REFUSED and adopted == []
        os.close(write_end)  # the front's copy: with the listener's closed too, the reader sees the end
        assert os.read(read_end, 1) == b""
    finally:
        os.close(read_end)
        listener.close()


async def _hello_app(scope: dict[str, Any], receive: Any, send: Any) -> None:
    """A minimal ASGI app: 200 ``adopted`` to any HTTP request."""
    assert scope["type"] == "http"
    await send({"type": "http.response.start", "status": 200, "headers": [(b"content-length", b"7")]})
    await send({"type": "http.response.body", "body": b"adopted"})


def _lab_server() -> Any:
    """A LabServer as uvicorn's ``_serve`` prepares it before its start (config loaded, lifespan made)."""
    import uvicorn

    from server.sessions.shutdown import LabServer

    config = uvicorn.Config(_hello_app, lifespan="off", log_level="warning")
    config.load()
    server = LabServer(config, manager=cast(Any, None), jobs=cast(Any, None))
    server.lifespan = config.lifespan_class(config)
    return server


def test_a_worker_s_uvicorn_serves_an_adopted_connection_from_the_head_the_front_read() -> None:
    server = _lab_server()
    client, accepted = _connection()

    async def main() -> bool:
        accepted.setblocking(False)
        adopted = await server.adopt(accepted, b"GET /x HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        await asyncio.sleep(0.2)  # (the app answers on the loop)
        return bool(adopted)

    try:
        assert asyncio.run(main())
        answer = client.recv(4096)
        assert answer.startswith(b"HTTP/1.1 200") and answer.endswith(b"adopted"), answer
    finally:
        client.close()
        accepted.close()


def test_a_worker_refuses_what_it_cannot_serve_and_leaves_the_socket_untouched() -> None:
    class Elsewise:  # (a protocol class of another signature than uvicorn's startup makes)
        def __init__(self) -> None:
            pass

    server = _lab_server()
    server.config.http_protocol_class = Elsewise
    client, accepted = _connection()
    try:
        assert asyncio.run(server.adopt(accepted, HEAD)) is False
        server.config.http_protocol_class = _lab_server().config.http_protocol_class
        server.should_exit = True  # stopping
        assert asyncio.run(server.adopt(accepted, HEAD)) is False
        client.sendall(b"still there")
        accepted.settimeout(5)
        assert accepted.recv(64) == b"still there"
    finally:
        client.close()
        accepted.close()
