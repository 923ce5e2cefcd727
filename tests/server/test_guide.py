"""The user guide the page links to (issue 30, point 8): ``/guide`` and ``/guide/{name}.md``
serve the docs' own files, refuse any other name, and the wheel ships them."""

from __future__ import annotations

import re
from pathlib import Path

from fastapi.testclient import TestClient

ROOT = Path(__file__).resolve().parents[2]


def test_the_user_guide_s_markdown_is_served_as_written(client: TestClient) -> None:
    r = client.get("/guide/user-guide.md")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/markdown")
    assert r.text == (ROOT / "docs" / "user-guide.md").read_text(encoding="utf-8")
    page = client.get("/guide")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert '<script type="module" src="/js/guide.js">' in page.text


def test_a_name_that_is_not_a_doc_gets_a_404_naming_it(client: TestClient) -> None:
    for name in ("no-such-doc", "User-Guide", "..", "README", "a" * 41):
        r = client.get(f"/guide/{name}.md")
        assert r.status_code == 404, (name, r.status_code)
        assert "name" in r.json()["detail"], r.text


def test_the_wheel_ships_the_docs_and_the_guide_page() -> None:
    setup = (ROOT / "setup.py").read_text(encoding="utf-8")
    assert re.search(r'"server\.api\.doc_files": \("docs", \["\*\.md"\]\)', setup)
    assert '"guide.html"' in setup
