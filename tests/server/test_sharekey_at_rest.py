"""A share key at rest: the run library keeps it (for a restart, ``server/runs/restore.py``) in an
owner-only file, and nothing but ``POST /share`` ever answers with it: not the run listings and
descriptions, the CSV/.mat/replay/recording exports of runs and sessions, the bundle, the
session's own answers, the ``iwip-lab runs`` commands, nor any log record."""

from __future__ import annotations

import io
import logging
import os
import stat
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io
from fastapi.testclient import TestClient

from iwip_lab.cli.main import main as cli_main
from sim_core.io.userdata import data_dir
from sim_core.runlib import RunLibrary

from .helpers import manager_of
from .test_privacy import other_browser


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def umask_022() -> Iterator[None]:
    """The usual umask (what a new file would get without the library's own modes: 0644 / 0755)."""
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_the_library_file_and_the_folder_it_makes_are_owner_only(tmp_path: Path, umask_022: None) -> None:
    path = tmp_path / "new" / "runs.sqlite"
    lib = RunLibrary(path)
    run = lib.begin_run(dt=1e-3, config={"sim.dt": 1e-3}, share_key="k" * 22)
    lib.append_rows(run, 0, np.zeros((3, len(lib.columns(run)))))
    assert _mode(path.parent) == 0o700 and _mode(path) == 0o600
    for part in ("runs.sqlite-wal", "runs.sqlite-shm"):  # SQLite gives them the file's mode
        assert (path.parent / part).exists() and _mode(path.parent / part) == 0o600
    lib.close()


def test_an_older_looser_library_in_the_data_folder_is_tightened_and_another_folder_is_left(
    tmp_path: Path, umask_022: None
) -> None:
    folder = data_dir()  # tests/conftest.py: a temporary IWIP_DATA_DIR
    folder.chmod(0o755)
    old = folder / "runs.sqlite"
    RunLibrary(old).close()
    old.chmod(0o644)  # what a lab before the share key left
    RunLibrary(old).close()
    assert _mode(old) == 0o600 and _mode(folder) == 0o700
    mine = tmp_path / "shared-folder"  # a folder the user named (IWIP_RUNLIB_PATH): its mode is theirs
    mine.mkdir(mode=0o755)
    RunLibrary(mine / "runs.sqlite").close()
    assert _mode(mine) == 0o755 and _mode(mine / "runs.sqlite") == 0o600
    for part in folder.glob("runs.sqlite*"):  # the data folder is every test's: no library left in it
        part.unlink()


def _strings(obj: Any) -> Iterator[str]:
    """Every text in a loaded .mat (structs, cells, char arrays)."""
    if isinstance(obj, str):
        yield obj
    elif isinstance(obj, np.ndarray):
        if obj.dtype.names:
            for name in obj.dtype.names:
                yield name
                yield from _strings(obj[name])
        elif obj.dtype.kind in "OUS":
            for item in obj.flat:
                yield from _strings(item)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield str(k)
            yield from _strings(v)


def _texts(path: str, content: bytes) -> list[str]:
    """What an answer carries, as texts: a zip's members, a .mat's strings, else the body."""
    if path.endswith(".zip"):
        with zipfile.ZipFile(io.BytesIO(content)) as zf:
            return [zf.read(name).decode("utf-8", "replace") for name in zf.namelist()]
    if path.endswith(".mat"):
        return list(_strings(scipy.io.loadmat(io.BytesIO(content))))
    return [content.decode("utf-8", "replace")]


def test_the_stored_key_is_in_no_answer_export_cli_output_or_log_record(
    make_client: Callable[..., TestClient],
    tmp_path: Path,
    caplog: pytest.LogCaptureFixture,
    capsys: pytest.CaptureFixture[str],
) -> None:
    db = tmp_path / "runs.sqlite"
    caplog.set_level(logging.INFO)  # every record of INFO and up (numba's DEBUG would cost seconds),
    caplog.set_level(logging.DEBUG, logger="iwip")  # and every one of the lab's own
    alice = make_client(runlib_path=str(db), runlib_checkpoint=1e-6)
    sid = alice.post("/api/sessions", json={}).json()["id"]
    assert alice.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 400}).status_code == 200
    key = alice.post(f"/api/sessions/{sid}/share").json()["key"]
    assert alice.post(f"/api/sessions/{sid}/control", json={"action": "reset"}).status_code == 200  # a stored run
    assert alice.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 300}).status_code == 200
    bob = other_browser(alice)
    joined = bob.post(f"/api/sessions/{sid}/join", json={"key": key})
    assert joined.status_code == 200 and key not in joined.text
    runs = manager_of(alice).runs
    assert runs is not None and runs.flush(timeout=30)
    stored, recording = sorted(runs.library.list_runs(), key=lambda r: r["created"])
    assert (stored["reason"], recording["state"]) == ("reset", "recording")
    assert runs.library.share_key(recording["id"]) == key  # the library does hold it,
    assert runs.library.share_key(stored["id"]) is None  # (not for a finished run)

    answers = ["/api/runs", "/api/sessions", f"/api/sessions/{sid}", f"/api/sessions/{sid}/events"]
    for run in (stored["id"], recording["id"]):
        base = f"/api/runs/{run}"
        answers += [base, f"{base}/rows", f"{base}/export.csv", f"{base}/replay.json", f"{base}/export.mat"]
        answers.append(f"{base}/recording.html")
    s = f"/api/sessions/{sid}"
    answers += [f"{s}/rows", f"{s}/export.csv", f"{s}/export.mat", f"{s}/config", f"{s}/bundle.zip"]
    answers.append(f"{s}/recording.html")
    for path in answers:  # but answers none of them
        r = alice.get(path)
        assert r.status_code == 200, (path, r.text[:200])
        texts = _texts(path, r.content)
        assert texts and not any(key in t for t in texts), path

    for fmt, suffix in (("csv", ".csv"), ("replay", ".json"), ("mat", ".mat")):  # nor the CLI
        out = tmp_path / f"out{suffix}"
        assert cli_main(["runs", "--db", str(db), "export", recording["id"], "--format", fmt, "--out", str(out)]) == 0
        assert not any(key in t for t in _texts(str(out), out.read_bytes())), fmt
    for args in (["list", "--json"], ["list"], ["show", recording["id"], "--json"], ["show", recording["id"]]):
        assert cli_main(["runs", "--db", str(db), *args]) == 0
        printed = capsys.readouterr()
        assert recording["id"] in printed.out and key not in printed.out + printed.err, args
    assert caplog.records and not any(key in rec.getMessage() for rec in caplog.records)
