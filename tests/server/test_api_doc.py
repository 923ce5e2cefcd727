"""docs/api.md against the app: every route the lab serves is documented there, and every
route the document names (a backticked ``METHOD /path``, ``WS`` for a WebSocket) is served."""

from __future__ import annotations

import re
from pathlib import Path

from fastapi.routing import iter_route_contexts
from starlette.routing import Mount, WebSocketRoute

from server.app import create_app

from .helpers import lab_settings

API_DOC = Path(__file__).resolve().parents[2] / "docs" / "api.md"
# `GET /api/sessions/{id}/rows?t0=...`, `WS /api/sessions/{id}/stream`: the method, then the path up to a space, ? or `
DOCUMENTED = re.compile(r"`(GET|POST|PUT|PATCH|DELETE|WS) (/[^`\s?]*)")


def _normal(method: str, path: str) -> tuple[str, str]:
    """(method, path) with every path parameter written ``{}``: the document says ``{id}``
    where the code says ``{session_id}``."""
    return method, re.sub(r"\{[^}]*\}", "{}", path)


def served_routes() -> set[tuple[str, str]]:
    """Every (method, path) of the app: HTTP routes (HEAD aside), WebSockets as ``WS``, and a
    mount of static files as ``GET <prefix>/{file}``."""
    app = create_app(lab_settings())
    served: set[tuple[str, str]] = set()
    for context in iter_route_contexts(app.routes):
        route, path = context.original_route, context.path
        assert path is not None, route
        if isinstance(route, Mount):
            served.add(_normal("GET", f"{path}/{{file}}"))
        elif isinstance(route, WebSocketRoute):  # FastAPI's APIWebSocketRoute too
            served.add(_normal("WS", path))
        else:
            served.update(_normal(method, path) for method in context.methods or () if method != "HEAD")
    return served


def documented_routes() -> set[tuple[str, str]]:
    """Every (method, path) docs/api.md names."""
    return {_normal(method, path) for method, path in DOCUMENTED.findall(API_DOC.read_text(encoding="utf-8"))}


def test_the_route_scanner_reads_the_forms_the_document_uses() -> None:
    text = '`GET /api/sessions/{id}/rows?t0=&t1=` and `PUT /api/sessions/{id}/view {"t": 2.5}`, `WS /x/{a}`'
    found = {_normal(m, p) for m, p in DOCUMENTED.findall(text)}
    assert found == {("GET", "/api/sessions/{}/rows"), ("PUT", "/api/sessions/{}/view"), ("WS", "/x/{}")}


def test_every_served_route_is_documented_in_api_md() -> None:
    served = served_routes()
    assert ("GET", "/api/health") in served and ("WS", "/api/sessions/{}/stream") in served  # the scan sees them
    assert len(served) >= 60
    missing = sorted(served - documented_routes())
    assert not missing, f"routes the lab serves that docs/api.md does not name: {missing}"


def test_every_route_api_md_names_is_served() -> None:
    unknown = sorted(documented_routes() - served_routes())
    assert not unknown, f"routes docs/api.md names that the lab does not serve: {unknown}"
