"""Imported presets owned by the browser that imported them: private, shared by their stored name, bounded per browser.

- **Where.** An import is saved among the user's presets (``IWIP_DATA_DIR/presets``, where the
  lab finds every preset it runs) as ``<label>.<key>.toml``: ``label`` the name it was
  uploaded under (at most :data:`LABEL_MAX` characters), ``key`` 128 random bits made for
  this import. So no browser's import takes, or overwrites, another's name. Its first line
  records its owner, a hash of the browser identity (never the identity itself):
  ``# iwip-lab import; owner <tag>`` (a TOML comment).
- **Who sees it.** A browser lists its own imports with the shipped presets (and the
  wizard's saves), never another browser's (``GET /api/presets``).
- **Sharing.** The stored name is the import's share, as a share key is a session's: whoever
  is given it may run it (``POST /api/sessions`` ``{"preset": NAME}``, a control's ``preset``).
  Its owner revokes it (:func:`revoke_share`, ``DELETE /api/presets/{name}/share``): the import
  is stored under a new key, and the old name runs nothing any more.
- **Bounds.** A browser keeps at most ``IWIP_MAX_IMPORTS_PER_OWNER`` imports (one more: 409)
  of at most ``IWIP_MAX_IMPORT_BYTES_PER_OWNER`` bytes together, as stored (more: 413);
  re-importing a label it has, with ``overwrite``, replaces that import in place (its stored
  name stays). The check and the write are one step under a lock of this process.
"""

from __future__ import annotations

import hashlib
import os
import re
import threading
from dataclasses import dataclass
from pathlib import Path

from server.auth.privacy import new_secret
from server.sessions.errors import SessionError
from server.settings import Settings
from sim_core.config.presets import user_presets_dir

LABEL_MAX = 57  # characters of an import's label: with "." and its 22-character key, a preset name's 80
MARK = "# iwip-lab import; owner "  # the first line of an imported preset's file, then its owner's tag
_STORED = re.compile(r"(?P<label>.+)\.(?P<key>[A-Za-z0-9_-]{22})")
_HEAD_BYTES = 120  # bytes of a file read to find its mark
_save_lock = threading.Lock()


class ImportCountError(SessionError):
    """The browser keeps its maximum number of imported presets already (HTTP 409)."""

    def __init__(self, limit: int) -> None:
        super().__init__(
            f"this browser keeps {limit} imported presets already (IWIP_MAX_IMPORTS_PER_OWNER):"
            " replace one (overwrite) instead"
        )


class ImportBytesError(SessionError):
    """The browser's imported presets would hold more bytes than allowed (HTTP 413)."""

    status_code = 413

    def __init__(self, total: int, limit: int) -> None:
        super().__init__(
            f"this browser's imported presets would hold {total} B, more than {limit} B"
            " (IWIP_MAX_IMPORT_BYTES_PER_OWNER)"
        )


class LabelTakenError(Exception):
    """The browser has an import of this label already and did not ask to overwrite it."""


@dataclass(frozen=True)
class Imported:
    """One imported preset: its stored ``name`` (what sessions run), its ``label`` (as uploaded),
    its owner's ``tag`` and its ``size`` on disk (B)."""

    name: str
    label: str
    tag: str
    size: int


def owner_tag(owner: str) -> str:
    """The tag an import of the browser ``owner`` carries (128 bits of SHA-256; the identity is not recoverable)."""
    return hashlib.sha256(f"iwip-lab import owner:{owner}".encode()).hexdigest()[:32]


def _read(path: Path) -> Imported | None:
    """The import stored at ``path``, or None (not an import: the wizard's saves, a base...)."""
    match = _STORED.fullmatch(path.stem)
    if match is None:
        return None
    try:
        with path.open("rb") as f:
            head = f.readline(_HEAD_BYTES).decode("utf-8", "replace").strip()
            size = os.fstat(f.fileno()).st_size
    except OSError:
        return None
    if not head.startswith(MARK):
        return None
    return Imported(path.stem, match["label"], head[len(MARK) :], size)


def all_imports() -> list[Imported]:
    """Every imported preset of the lab (every browser's), by stored name."""
    folder = user_presets_dir()
    if not folder.is_dir():
        return []
    found = (_read(path) for path in sorted(folder.glob("*.toml")))
    return [imported for imported in found if imported is not None]


def owned_by(owner: str) -> list[Imported]:
    """The imported presets of the browser ``owner``."""
    tag = owner_tag(owner)
    return [imported for imported in all_imports() if imported.tag == tag]


def hidden_from(owner: str) -> set[str]:
    """The stored names of the other browsers' imports (what ``owner``'s listing leaves out)."""
    tag = owner_tag(owner)
    return {imported.name for imported in all_imports() if imported.tag != tag}


def stored_name(owner: str, label: str) -> str:
    """The stored name an import of ``label`` by ``owner`` takes: its import of that label's,
    else a new one (a fresh 128-bit key)."""
    previous = next((imported for imported in owned_by(owner) if imported.label == label), None)
    return previous.name if previous is not None else f"{label}.{new_secret()}"


def save(owner: str, label: str, text: str, name: str, overwrite: bool, settings: Settings) -> Imported:
    """Save ``text`` (validated already as preset ``name``, from :func:`stored_name`) as the
    browser ``owner``'s import of ``label``, or, with ``overwrite``, in place of its import of
    that label (whose stored name it keeps). Raises :class:`LabelTakenError`,
    :class:`ImportCountError` (409), :class:`ImportBytesError` (413); nothing written then."""
    tag = owner_tag(owner)
    content = f"{MARK}{tag}\n{text}"
    size = len(content.encode("utf-8"))
    with _save_lock:
        mine = owned_by(owner)
        previous = next((imported for imported in mine if imported.label == label), None)
        if previous is not None and not overwrite:
            raise LabelTakenError(label)
        others = [imported for imported in mine if imported is not previous]
        if len(others) + 1 > settings.max_imports_per_owner:
            raise ImportCountError(settings.max_imports_per_owner)
        total = sum(imported.size for imported in others) + size
        if total > settings.max_import_bytes_per_owner:
            raise ImportBytesError(total, int(settings.max_import_bytes_per_owner))
        stored = previous.name if previous is not None else name
        path = user_presets_dir() / f"{stored}.toml"
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".toml.tmp")
        tmp.write_text(content, encoding="utf-8")
        tmp.replace(path)
    return Imported(stored, label, tag, size)


class UnknownImportError(SessionError):
    """No import of this browser by that stored name (another's answers the same: HTTP 404)."""

    status_code = 404

    def __init__(self, name: str) -> None:
        super().__init__(f"unknown imported preset {name!r} of this browser (GET /api/presets lists them)")


def revoke_share(owner: str, name: str) -> Imported:
    """Revoke the share of the browser ``owner``'s import stored as ``name``: it is stored under a
    new key (a fresh 128-bit one: its label and contents unchanged), so whoever was given the old
    name can run it no more; returns the import as now stored. Another browser's import, or none:
    :class:`UnknownImportError` (404), nothing changed."""
    with _save_lock:
        previous = next((imported for imported in owned_by(owner) if imported.name == name), None)
        if previous is None:
            raise UnknownImportError(name)
        renamed = f"{previous.label}.{new_secret()}"
        folder = user_presets_dir()
        (folder / f"{name}.toml").replace(folder / f"{renamed}.toml")
    return Imported(renamed, previous.label, previous.tag, previous.size)
