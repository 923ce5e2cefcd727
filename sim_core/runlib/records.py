"""The run library's tables and the checks of what goes in them (``store.py`` holds the library itself).

The SQL schema (:data:`SCHEMA_SQL`, made on every open where missing), its version and the
columns added since, the errors the library raises, the checks of names and tags, JSON text
without NaN, the library file's owner-only modes, and a run's description from its row.

Secrets at rest: a run being recorded keeps its session's share key (``server/auth/privacy.py``),
so a restarted lab gives the share link back; the key is read only by ``RunLibrary.share_key``
(never by the listings, descriptions or exports) and is cleared when the run ends. The file
(and its ``-wal``/``-shm``, which SQLite makes with the file's mode) is therefore owner-only,
0600, and a folder the library makes is 0700, as is the lab's data folder (:func:`default_path`'s).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim_core.config.values import REGISTRY
from sim_core.io.userdata import data_dir

BLOCK_ROWS = 4096  # rows per stored block (about 0.95 MB before compression)
SCHEMA_VERSION = 1  # changes that an older lab can ignore (a new nullable column) keep it: see ADDED
ADDED = {
    "share_key": "TEXT",
    "lost_ranges": "TEXT",
}  # runs' columns added since schema 1 began, made on open where missing
FILE_MODE = 0o600  # the library file: it holds share keys
FOLDER_MODE = 0o700  # a folder the library makes, and the lab's data folder
REASONS = ("reset", "forked", "finished", "diverged", "interrupted")
REPLAY_KINDS = ("set", "push")  # the event kinds a replay document carries (sim_core.engine.simulation)
NAME_MAX = 200
TAG_MAX = 64
TAGS_MAX = 32

SCHEMA_SQL = """
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs(
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    tags TEXT NOT NULL DEFAULT '[]',
    session TEXT,
    owner TEXT,
    state TEXT NOT NULL,
    reason TEXT,
    preset TEXT,
    reading TEXT,
    controller TEXT,
    dt REAL NOT NULL,
    columns TEXT NOT NULL,
    config TEXT NOT NULL,
    replay TEXT,
    metrics TEXT,
    first_step INTEGER NOT NULL DEFAULT 0,
    steps INTEGER NOT NULL DEFAULT 0,
    lost_rows INTEGER NOT NULL DEFAULT 0,
    bytes INTEGER NOT NULL DEFAULT 0,
    events INTEGER NOT NULL DEFAULT 0,
    created REAL NOT NULL,
    updated REAL NOT NULL,
    finished REAL,
    pid INTEGER,
    share_key TEXT,
    lost_ranges TEXT
);
CREATE TABLE IF NOT EXISTS blocks(
    run_id TEXT NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    first_step INTEGER NOT NULL,
    n INTEGER NOT NULL,
    data BLOB NOT NULL
);
CREATE UNIQUE INDEX IF NOT EXISTS blocks_by_step ON blocks(run_id, first_step);
CREATE TABLE IF NOT EXISTS members(
    run_id TEXT NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    browser TEXT NOT NULL,
    PRIMARY KEY(run_id, browser)
);
CREATE TABLE IF NOT EXISTS events(
    run_id TEXT NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    step INTEGER NOT NULL,
    data TEXT NOT NULL,
    PRIMARY KEY(run_id, seq)
);
CREATE TABLE IF NOT EXISTS states(
    run_id TEXT NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    step INTEGER NOT NULL,
    events INTEGER NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY(run_id, step)
);
"""

INFO_FIELDS = (
    "id name tags session state reason preset reading controller dt first_step steps lost_rows lost_ranges bytes "
    "events created updated finished metrics owner"
).split()
# what a run's listing selects: the columns of INFO_FIELDS, then the system.name of its configuration
INFO_SELECT = ", ".join(INFO_FIELDS) + ", json_extract(config, '$.\"system.name\"')"


class RunLibraryError(ValueError):
    """A request the library refuses (bad name, tag, rows out of order); ``field`` names the culprit."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message

    def __reduce__(self) -> tuple[type, tuple[str, str]]:  # (raised in a worker process, re-raised in the lab)
        return type(self), (self.field, self.message)


class UnknownRunError(KeyError):
    """No run with this id (or not visible to the asker)."""

    def __init__(self, run_id: str) -> None:
        super().__init__(run_id)
        self.run_id = run_id


def mat_meta(run_id: str, info: Mapping[str, Any]) -> dict[str, Any]:
    """The ``meta`` struct of a stored run's .mat export (``sim_core/io/matio.py``) from its
    :meth:`RunLibrary.get_run` info: names, dt (s), reason, first step, configuration as JSON."""
    return {
        "run": run_id,
        "name": info["name"],
        "preset": info["preset"] or "",
        "reading": info["reading"] or "",
        "controller": info["controller"] or "",
        "dt": info["dt"],
        "reason": info["reason"] or "",
        "first_step": info["first_step"],
        "config_json": json.dumps(info["config"]),
    }


def default_path() -> Path:
    """``data_dir()/runs.sqlite`` (``IWIP_DATA_DIR``)."""
    return data_dir() / "runs.sqlite"


def make_private_file(path: Path) -> None:
    """Make ``path``'s folder (0700 when made here, or when it is the lab's data folder) and the
    file itself (0600, made so before SQLite opens it; an older, looser file of this user is
    tightened): the library holds share keys."""
    folder = path.parent
    if not folder.is_dir():
        folder.mkdir(parents=True, exist_ok=True, mode=FOLDER_MODE)
        tighten(folder, FOLDER_MODE)  # (made meanwhile by another process: the same rule)
    elif folder.resolve() == data_dir().resolve():
        tighten(folder, FOLDER_MODE)
    with contextlib.suppress(FileExistsError):  # an existing library: tightened below
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, FILE_MODE))
    for part in (path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")):
        if part.exists():
            tighten(part, FILE_MODE)


def tighten(path: Path, mode: int) -> None:
    """Take away what ``path`` grants beyond ``mode`` (only on what this user owns: a folder of
    somebody else's is left as it is)."""
    st = path.stat()
    if st.st_uid == os.getuid() and st.st_mode & 0o777 & ~mode:
        os.chmod(path, st.st_mode & 0o777 & mode)


def json_text(value: Any) -> str:
    """``value`` as JSON text (NaN refused; numpy values and arrays as plain numbers and lists)."""
    return json.dumps(value, allow_nan=False, default=jsonable)


def jsonable(value: Any) -> Any:
    """``json.dumps``' default: a numpy scalar as its Python number (TypeError for anything else)."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def finite(obj: Any) -> Any:
    """``obj`` with non-finite floats as None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def clean_name(name: Any) -> str:
    """A run name: text of 1-200 characters without control characters (raises RunLibraryError)."""
    if not isinstance(name, str) or not name.strip():
        raise RunLibraryError("name", "expected a non-empty text")
    if len(name) > NAME_MAX or any(ord(c) < 32 for c in name):
        raise RunLibraryError("name", f"at most {NAME_MAX} characters, no control characters")
    return name.strip()


def clean_tags(tags: Any) -> list[str]:
    """Tags: a list of at most 32 texts of 1-64 characters (letters, digits, ``-_.:``), duplicates dropped."""
    if not isinstance(tags, list | tuple) or len(tags) > TAGS_MAX:
        raise RunLibraryError("tags", f"expected a list of at most {TAGS_MAX} tags")
    out: list[str] = []
    for i, tag in enumerate(tags):
        ok = isinstance(tag, str) and 0 < len(tag) <= TAG_MAX and all(c.isalnum() or c in "-_.:" for c in tag)
        if not ok:
            raise RunLibraryError(f"tags[{i}]", f"expected 1-{TAG_MAX} letters, digits or -_.: , got {tag!r}")
        if tag not in out:
            out.append(tag)
    return out


def process_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (one of another user's counts: signalling it is refused, not unknown)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_info(row: Sequence[Any]) -> dict[str, Any]:
    """A run's description from its :data:`INFO_SELECT` columns (JSON decoded, ``system`` its
    system.name, t_start and duration in s;
    ``shared``: it has no owner, e.g. the shared ``default`` session's: everybody's; the owner itself is not told)."""
    info = dict(zip(INFO_FIELDS, row[:-1], strict=True))
    info["system"] = row[-1] or REGISTRY.spec("system.name").default  # a configuration without it: the default
    info["shared"] = info.pop("owner") is None
    info["tags"] = json.loads(info["tags"])
    info["metrics"] = json.loads(info["metrics"]) if info["metrics"] else None
    info["lost_ranges"] = json.loads(info["lost_ranges"]) if info["lost_ranges"] else []
    info["t_start"] = info["first_step"] * info["dt"]
    info["duration"] = info["steps"] * info["dt"]
    return info


def unfinished_replay(
    preset: str | None, reading: str | None, config: dict[str, Any], events: list[dict[str, Any]], steps: int, dt: float
) -> dict[str, Any]:
    """The replay document of a run not finished (interrupted, still recording): its start
    configuration, its set/push ``events`` up to its stored ``steps`` (dt in s)."""
    from sim_core.engine.simulation import REPLAY_VERSION

    kept = [
        {k: e[k] for k in ("step", "t", "kind", "changes")}
        for e in events
        if e.get("kind") in REPLAY_KINDS and e["step"] <= steps
    ]
    return {
        "version": REPLAY_VERSION,
        "preset": preset,
        "reading": reading,
        "config": config,
        "events": kept,
        "steps": steps,
        "duration": steps * dt,
    }
