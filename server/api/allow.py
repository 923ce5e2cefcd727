"""``OPTIONS`` and 405 answers whose ``Allow`` header lists every method of the path (all its routes)."""

from __future__ import annotations

from starlette.routing import BaseRoute, Match, Mount
from starlette.types import ASGIApp, Message, Receive, Scope, Send

STATIC_METHODS = frozenset({"GET", "HEAD"})
"""The methods of a mounted folder of files (``StaticFiles``)."""
PROBED_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")
"""The methods each route is asked about (through its public ``matches``)."""


def methods_of(routes: list[BaseRoute], scope: Scope) -> set[str]:
    """Every HTTP method some route of ``routes`` answers at ``scope``'s path (empty: no route there)."""
    methods: set[str] = set()
    for route in routes:
        match, child = route.matches(scope)
        if match is Match.NONE:
            continue
        if isinstance(route, Mount):  # matches every method: ask its routes, or a folder of files
            inner = route.routes
            methods |= methods_of(list(inner), {**scope, **child}) if inner else STATIC_METHODS
            continue
        methods |= {m for m in PROBED_METHODS if route.matches({**scope, "method": m})[0] is Match.FULL}
    return methods


class AllowedMethods:
    """ASGI middleware: ``OPTIONS`` on a known path answers 204 with ``Allow`` (the path's methods and
    ``OPTIONS``); a 405 answer gets the same ``Allow`` (Starlette's own names the methods of the
    first matching route only). Other requests pass untouched (the routes are asked on these two only)."""

    def __init__(self, app: ASGIApp, routes: list[BaseRoute]) -> None:
        self.app = app
        self.routes = routes  # the application's router's list: routes added later are seen

    def allow(self, scope: Scope) -> bytes | None:
        """The ``Allow`` value of ``scope``'s path; None when no route is there."""
        methods = methods_of(self.routes, scope)
        return ", ".join(sorted(methods | {"OPTIONS"})).encode() if methods else None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if scope["method"] == "OPTIONS":
            allow = self.allow(scope)
            if allow is not None:
                headers = [(b"allow", allow), (b"content-length", b"0")]
                await send({"type": "http.response.start", "status": 204, "headers": headers})
                await send({"type": "http.response.body", "body": b""})
                return

        async def send_with_allow(message: Message) -> None:
            if message["type"] == "http.response.start" and message["status"] == 405:
                allow = self.allow(scope)
                if allow is not None:
                    kept = [(k, v) for k, v in message.get("headers", []) if k.lower() != b"allow"]
                    message = {**message, "headers": [*kept, (b"allow", allow)]}
            await send(message)

        await self.app(scope, receive, send_with_allow)
