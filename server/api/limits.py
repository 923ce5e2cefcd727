"""Input limits: the request body size (413 before reading it), bounded error lists, and the
error answers every operation declares in the OpenAPI."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable, Sequence
from typing import Any

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.api.models import ErrorMessage
from sim_core.engine.budget import human

ERROR_SCHEMA = ErrorMessage.model_json_schema()  # the refusals' model (server/api/models.py)
_DESCRIPTIONS = {
    "400": "Malformed request (e.g. a Content-Length that is not a number)",
    "408": "Request body not complete within IWIP_BODY_TIMEOUT (the connection is closed)",
    "401": "Missing or wrong token",
    "403": "Origin or Host not allowed",
    "404": "Unknown session or result",
    "409": "Not possible in the current state, or beyond a budget (the answer carries the estimate)",
    "410": "Rows the run library lost (the answer's missing names their steps; ?lost=skip exports the others)",
    "413": "Request body beyond IWIP_MAX_BODY_BYTES, or an answer beyond its size bound (the setting named)",
    "422": "Validation error naming the field",
    "429": "Too many concurrent jobs (IWIP_MAX_JOBS); retry after the Retry-After header's seconds",
}
_META = ("/api/health", "/api/presets", "/api/controllers", "/api/params")
_BODY_METHODS = ("post", "put", "patch", "delete")
_HEAVY_READS = (
    "/rows",
    "/export.csv",
    "/export.mat",
    "/bundle.zip",
)  # server/jobs/reads.py: a size bound (413) and a job slot (429)


async def _answer(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class BodyLimit:
    """ASGI middleware: an HTTP body beyond ``max_bytes`` gets 413 without being read (declared
    Content-Length) or as soon as the streamed bytes pass the limit; a body not complete within
    ``timeout`` s of its head gets 408 and its connection closed; the app sees the body only
    once it is known to fit (buffered, at most ``max_bytes``)."""

    def __init__(self, app: ASGIApp, max_bytes: int, timeout: float | None = None) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.timeout = timeout

    def _too_large(self, size: str) -> str:
        return f"request body of {size} is beyond the limit of {human(self.max_bytes)} (IWIP_MAX_BODY_BYTES)"

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = Headers(scope=scope).get("content-length")
        if declared is not None:
            if not declared.strip().isdigit():
                await _answer(send, 400, f"Content-Length {declared[:40]!r} is not a byte count")
                return
            if int(declared) > self.max_bytes:
                await _answer(send, 413, self._too_large(f"{int(declared):,} B"))
                return
        try:
            async with asyncio.timeout(self.timeout):
                first, total = await self._read(receive)
        except TimeoutError:
            detail = f"request body not complete within {self.timeout:g} s (IWIP_BODY_TIMEOUT)"
            await _answer(send, 408, detail)
            return
        if first is None:
            await _answer(send, 413, self._too_large(f"more than {total:,} B"))
        elif first["type"] != "http.request":  # the client went away
            await self.app(scope, _replay([first]), send)
        else:
            await self.app(scope, _replay([first], receive), send)

    async def _read(self, receive: Receive) -> tuple[Message | None, int]:
        """(the whole body as one message, or the disconnect that came instead; None beyond
        ``max_bytes``), and the bytes read."""
        chunks: list[bytes] = []
        total = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return message, total
            chunk = message.get("body", b"")
            total += len(chunk)
            if total > self.max_bytes:
                return None, total
            chunks.append(chunk)
            if not message.get("more_body", False):
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}, total


def _replay(messages: list[Message], then: Receive | None = None) -> Receive:
    """A receive callable giving ``messages`` first, then the original ``then`` (disconnects)."""
    queue = list(messages)

    async def receive() -> Message:
        if queue:
            return queue.pop(0)
        if then is None:
            return {"type": "http.disconnect"}
        return await then()

    return receive


def bounded_errors(errors: Sequence[dict[str, Any]], limit: int, total: int | None = None) -> list[dict[str, Any]]:
    """At most ``limit`` of ``errors`` (``total`` of them in all), plus one entry saying how many were left out."""
    kept = list(errors[:limit])
    total = len(errors) if total is None else total
    if total > limit:
        more = total - limit
        kept.append({"loc": ["body"], "msg": f"... and {more} more errors (not listed)", "type": "too_many_errors"})
    return kept


def _codes(path: str, method: str, op: dict[str, Any]) -> list[str]:
    """The error statuses ``method path`` can answer (besides the guard's 401/403)."""
    codes = ["401", "403"]
    has_input = bool(op.get("parameters")) or "requestBody" in op
    if method in _BODY_METHODS:
        codes += ["400", "408", "413"]
    if "{" in path:
        codes.append("404")
    if path.startswith("/api/") and path not in _META:
        codes.append("409")
    if path.endswith(("/export.csv", "/export.mat")) and path.startswith(("/api/runs/", "/api/sessions/")):
        codes.append("410")  # rows the run library lost (server/sessions/errors.py: RowsMissingError)
    if has_input:
        codes.append("422")
    if method == "get" and path.endswith(_HEAVY_READS):
        codes += ["413", "429"]
    if "compare" in path or path.endswith("/tune"):
        codes.append("429")
    return codes


def declare_errors(schema: dict[str, Any]) -> dict[str, Any]:
    """Add the error answers to every operation of an OpenAPI document (in place; returned)."""
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    components.setdefault("ErrorMessage", ERROR_SCHEMA)
    has_validation = "HTTPValidationError" in components
    for path, item in schema.get("paths", {}).items():
        for method, op in item.items():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            for code in _codes(path, method, op):
                if code in op["responses"]:
                    continue
                ref = "HTTPValidationError" if code == "422" and has_validation else "ErrorMessage"
                op["responses"][code] = {
                    "description": _DESCRIPTIONS[code],
                    "content": {"application/json": {"schema": {"$ref": f"#/components/schemas/{ref}"}}},
                }
    return schema


def openapi_with_errors(build: Callable[[], dict[str, Any]]) -> Callable[[], dict[str, Any]]:
    """Wrap FastAPI's ``app.openapi`` so the document declares every operation's errors (built once)."""
    cache: dict[str, Any] = {}

    def openapi() -> dict[str, Any]:
        if not cache:
            cache.update(declare_errors(build()))
        return cache

    return openapi
