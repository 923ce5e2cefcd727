"""/docs and /redoc name only the lab's own assets, which it serves (server/api/docs_assets.py)."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient

ASSET = re.compile(r"""(?:src|href)=["']([^"']+)["']|url:\s*['"]([^'"]+)['"]|spec-url=["']([^"']+)["']""")


@pytest.mark.parametrize(
    ("page", "expected"),
    [
        ("/docs", {"/vendor/swagger-ui/swagger-ui-bundle.js", "/vendor/swagger-ui/swagger-ui.css"}),
        ("/redoc", {"/vendor/redoc/redoc.standalone.js"}),
    ],
)
def test_docs_pages_use_local_assets_only(client: TestClient, page: str, expected: set[str]) -> None:
    r = client.get(page)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    csp = r.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "img-src 'self' data:" in csp
    urls = {next(g for g in m.groups() if g) for m in ASSET.finditer(r.text)}
    assert expected <= urls and "/openapi.json" in urls, urls
    outside = [u for u in urls if "//" in u]  # http://, https:// or protocol-relative
    assert outside == [], outside
    for url in urls - {"/openapi.json"}:
        asset = client.get(url)
        assert asset.status_code == 200 and len(asset.content) > 500, url
    assert "fonts.googleapis" not in r.text and "cdn." not in r.text


def test_the_oauth_redirect_is_local_and_the_docs_are_not_api_paths(client: TestClient) -> None:
    r = client.get("/docs/oauth2-redirect")
    assert r.status_code == 200 and "oauth2" in r.text.lower()
    spec = client.get("/openapi.json").json()
    assert not any(p.startswith(("/docs", "/redoc", "/vendor")) for p in spec["paths"])
