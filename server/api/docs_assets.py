"""The API's documentation pages, ``/docs`` (Swagger UI) and ``/redoc``, served with local assets.

FastAPI's self-hosted docs recipe: the app is made with ``docs_url=None, redoc_url=None`` and
these routes serve the same pages with their JavaScript, CSS and favicon from the lab itself
(``web/node_modules/swagger-ui-dist`` and ``web/node_modules/redoc/bundles``, installed from
the npm registry by ``./lab``), so that the pages work offline. No Google fonts, no CDN.
A Content-Security-Policy on the pages keeps them from loading anything from elsewhere.
Missing packages: the asset routes answer 503 naming the fix.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles

SWAGGER_PREFIX = "/vendor/swagger-ui"
REDOC_PREFIX = "/vendor/redoc"
DOCS_URL = "/docs"
REDOC_URL = "/redoc"
OAUTH2_REDIRECT_URL = "/docs/oauth2-redirect"
# The pages may load nothing from elsewhere: ReDoc's bundle still links one logo on a CDN
# (it hides the image when it fails to load), which this policy stops before any request.
CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; font-src 'self' data:; worker-src 'self' blob:; connect-src 'self'; "
    "frame-ancestors 'self'"
)


def _mount(app: FastAPI, prefix: str, directory: Path, package: str) -> None:
    """Serve ``directory`` at ``prefix``, or a 503 naming the npm package when it is missing."""
    if directory.is_dir():
        app.mount(prefix, StaticFiles(directory=directory), name=f"vendor-{package}")
        return

    async def missing(path: str) -> Response:
        return PlainTextResponse(
            f"{package} is not installed: run `./lab start` (it runs npm ci in web/)", status_code=503
        )

    app.add_api_route(f"{prefix}/{{path:path}}", missing, methods=["GET"], include_in_schema=False)


def _local_only(page: HTMLResponse) -> HTMLResponse:
    page.headers["Content-Security-Policy"] = CSP
    return page


def install_docs(app: FastAPI, web_dir: Path) -> None:
    """Add ``/docs``, its OAuth2 redirect, ``/redoc`` and their assets under ``/vendor/`` to ``app``.

    ``app`` must have been made with ``docs_url=None, redoc_url=None``; ``web_dir`` is the
    dashboard's folder (its ``node_modules`` holds the packages).
    """
    modules = web_dir / "node_modules"
    _mount(app, SWAGGER_PREFIX, modules / "swagger-ui-dist", "swagger-ui-dist")
    _mount(app, REDOC_PREFIX, modules / "redoc" / "bundles", "redoc")
    openapi_url = app.openapi_url or "/openapi.json"
    title = app.title

    @app.get(DOCS_URL, include_in_schema=False)
    async def swagger_ui() -> HTMLResponse:
        return _local_only(
            get_swagger_ui_html(
                openapi_url=openapi_url,
                title=f"{title} - Swagger UI",
                oauth2_redirect_url=OAUTH2_REDIRECT_URL,
                swagger_js_url=f"{SWAGGER_PREFIX}/swagger-ui-bundle.js",
                swagger_css_url=f"{SWAGGER_PREFIX}/swagger-ui.css",
                swagger_favicon_url=f"{SWAGGER_PREFIX}/favicon-32x32.png",
            )
        )

    @app.get(OAUTH2_REDIRECT_URL, include_in_schema=False)
    async def swagger_ui_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @app.get(REDOC_URL, include_in_schema=False)
    async def redoc() -> HTMLResponse:
        return _local_only(
            get_redoc_html(
                openapi_url=openapi_url,
                title=f"{title} - ReDoc",
                redoc_js_url=f"{REDOC_PREFIX}/redoc.standalone.js",
                redoc_favicon_url=f"{SWAGGER_PREFIX}/favicon-32x32.png",
                with_google_fonts=False,
            )
        )
