"""Imported presets' share links: their owner revokes one (``DELETE /api/presets/{name}/share``), the import then stored under a new name."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from pydantic import BaseModel, Field

from server.api.deps import OwnerDep
from server.auth import owned_presets
from server.sessions import scenario

router = APIRouter(prefix="/api/presets", tags=["presets"])

StoredName = Annotated[
    str,
    Path(
        min_length=24,
        max_length=80,
        pattern=r"^[A-Za-z0-9._-]+\.[A-Za-z0-9_-]{22}$",
        description="an import's stored name, <label>.<key> (POST .../import's imported.name)",
    ),
]


class ShareRevoked(BaseModel):
    """``DELETE /api/presets/{name}/share``: the revoked name and the import's new one."""

    revoked: str = Field(description="the stored name given out before: it runs nothing any more")
    name: str = Field(description="the import's new stored name (its new share, this browser's to give)")
    label: str = Field(description="the name it was imported under")


@router.delete("/{name}/share", response_model=ShareRevoked)
def revoke_share(name: StoredName, owner: OwnerDep) -> ShareRevoked:
    """Revoke the share of this browser's import ``name`` (``server/auth/owned_presets.py``): it
    is stored under a new key, so whoever was given ``name`` can run it no more (sessions running
    it go on); 404 for an import that is not this browser's."""
    saved = owned_presets.revoke_share(owner, name)
    scenario.clear_cache()
    return ShareRevoked(revoked=name, name=saved.name, label=saved.label)
