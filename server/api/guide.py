"""The user guide in the page: ``/guide`` (``web/guide.html`` renders a doc's Markdown) and the shipped docs at ``/guide/{name}.md``."""

from __future__ import annotations

import re

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse, PlainTextResponse

from server.settings import WEB_DIR
from sim_core.io.package_data import package_folder

DOCS_DIR = package_folder("server.api.doc_files", "docs")
"""The docs' Markdown (``docs/*.md``; the wheel ships them as ``server.api.doc_files``)."""
DOC_NAME = re.compile(r"^[a-z0-9-]{1,40}$")
NO_FOREIGN_FRAMES = {"Content-Security-Policy": "frame-ancestors 'self'"}

router = APIRouter()


@router.get("/guide", include_in_schema=False)
async def guide_page() -> FileResponse:
    """The page that shows a doc (``?doc=NAME``, the user guide by default) rendered."""
    return FileResponse(WEB_DIR / "guide.html", media_type="text/html", headers=NO_FOREIGN_FRAMES)


@router.get("/guide/{name}.md", include_in_schema=False)
async def guide_markdown(name: str) -> PlainTextResponse:
    """The Markdown of ``docs/NAME.md``; 404 naming ``name`` for any other name."""
    path = DOCS_DIR / f"{name}.md"
    if not DOC_NAME.fullmatch(name) or not path.is_file():
        raise HTTPException(
            status_code=404, detail=f"name: no document {name!r} (docs/*.md: lowercase letters, digits, -)"
        )
    return PlainTextResponse(path.read_text(encoding="utf-8"), media_type="text/markdown; charset=utf-8")
