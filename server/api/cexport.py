"""Download C: the session's current controller as a verified C99 module, zipped.

``GET /api/sessions/{id}/export-c.zip?real=double|float`` generates the module from the
session's configuration as it is now (live gains included; the IWIP's, the TORA's or the
Acrobot's controller, ``system.name``), with test vectors from a fresh
headless run of that configuration (at most ``MAX_VECTOR_SECONDS`` s), verifies it with the
system compiler (``sim_core.codegen.export``) and answers the folder as a zip. The work runs
in FastAPI's thread pool, never on the event loop, and at most ``MAX_CONCURRENT`` at once.
"""

from __future__ import annotations

import io
import tempfile
import threading
import zipfile
from pathlib import Path
from typing import Annotated, Literal

from fastapi import APIRouter, Query
from fastapi.responses import Response

from server.api.deps import SessionDep
from server.api.models import ErrorMessage
from server.api.validation import validation_error
from server.sessions.errors import SessionError
from sim_core.codegen import CodegenError
from sim_core.codegen.cmodule import EXPORTABLE
from sim_core.codegen.export import MAX_VECTOR_STEPS, ExportError, export

router = APIRouter(prefix="/api/sessions", tags=["export"])

MAX_VECTOR_SECONDS = 120.0  # s of simulated time in the test vectors
MAX_CONCURRENT = 2
_slots = threading.BoundedSemaphore(MAX_CONCURRENT)


class ExportUnavailableError(SessionError):
    """No C compiler, or every export slot busy (HTTP 503)."""

    status_code = 503


class ExportVerificationError(SessionError):
    """The generated module did not reproduce the kernel (HTTP 500: a bug, never the user's input)."""

    status_code = 500


def _zip(folder: Path) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(folder.iterdir()):
            zf.write(path, arcname=f"iwip_controller/{path.name}")
    return buf.getvalue()


@router.get(
    "/{session_id}/export-c.zip",
    response_class=Response,
    responses={
        200: {"content": {"application/zip": {}}, "description": "the module, test vectors, sketch, README, report"},
        503: {"model": ErrorMessage, "description": "no C compiler on the server, or too many exports at once"},
        500: {
            "model": ErrorMessage,
            "description": "the generated module did not reproduce the kernel (verification failed)",
        },
    },
)
def export_c(
    session: SessionDep,
    real: Annotated[Literal["double", "float"], Query(description="the C real type")] = "double",
) -> Response:
    """The session's controller (gains as they are now) as ``iwip_controller/*`` in a zip."""
    with session.lock:
        cfg = dict(session.sim.config)
        preset = session.sim.preset
        reading = session.sim.reading
        t_now = session.sim.t
    name = cfg["controller.name"]
    if name not in EXPORTABLE:
        msg = f"controller {name!r} has no C export (exportable: {', '.join(EXPORTABLE)})"
        raise validation_error([{"loc": ("controller.name",), "msg": msg, "type": "value_error"}], ("session",))
    if not _slots.acquire(blocking=False):
        raise ExportUnavailableError("too many C exports at once; try again in a few seconds")
    try:
        duration = min(float(cfg["sim.duration"]), MAX_VECTOR_SECONDS, MAX_VECTOR_STEPS * float(cfg["sim.dt"]))
        lines = (
            f"Configuration: session {session.id} (preset {preset}, reading {reading}) as it was at t = {t_now:.3f} s.",
        )
        with tempfile.TemporaryDirectory(prefix="iwip-export-c-") as tmp:
            out = Path(tmp) / "iwip_controller"
            try:
                report = export(cfg, out, real=real, source_lines=lines, duration=duration)
            except ExportError as exc:
                raise ExportVerificationError(f"C export failed verification: {exc}") from None
            except CodegenError as exc:
                raise ExportUnavailableError(f"C export unavailable: {exc}") from None
            body = _zip(out)
    finally:
        _slots.release()
    system = cfg.get("system.name", "iwip")
    label = name if system == "iwip" else f"{system}-{name}"  # the IWIP's name as before; tora-astw, ...
    headers = {
        "Content-Disposition": f'attachment; filename="iwip-{label}-{real}.zip"',
        "X-IWIP-Max-Rel-Error": repr(report["max_rel_error"]),
        "X-IWIP-Verified": "1" if report["passed"] else "0",
    }
    return Response(body, media_type="application/zip", headers=headers)
