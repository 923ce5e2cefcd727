"""Where the browser dashboard (web/) and the viser 3D view are mounted on the app.

Owned by the web/3D work; the API work only calls :func:`mount_web` from ``create_app``.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI


def mount_web(app: FastAPI, manager: Any, settings: Any) -> None:
    """Mount the dashboard at ``/`` and the proxied viser view; start the 3D scene."""
    return None
