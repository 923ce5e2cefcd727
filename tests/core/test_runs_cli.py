"""``iwip-lab runs``: list, show, export (CSV byte-identical, replay re-runs to the same CSV, .mat), delete; bad input exits 2."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from iwip_lab.cli.main import main
from sim_core import Simulation
from sim_core.config.presets import load_preset
from sim_core.engine import layout as Lo
from sim_core.io.logcsv import write_csv
from sim_core.runlib import RunLibrary


@pytest.fixture
def stored(tmp_path: Path) -> tuple[Path, str, Simulation]:
    sim = Simulation(load_preset("sim-s1-case1").overrides, preset="sim-s1-case1")
    sim.step(1500)
    sim.set({"controller.astw.mu": 0.03})
    sim.step(1500)
    db = tmp_path / "runs.sqlite"
    lib = RunLibrary(db)
    run = lib.begin_run(dt=sim.dt, config=sim.reset_config, preset=sim.preset, controller="astw", name="first")
    lib.append_rows(run, 0, sim.log)
    lib.add_events(run, [e.to_json() for e in sim.events])
    lib.finish_run(run, reason="reset", metrics={"ise": 0.5}, replay=sim.replay_document())
    lib.close()
    return db, run, sim


def _csv(log: np.ndarray) -> str:
    buf = io.StringIO()
    write_csv(log, buf)
    return buf.getvalue()


def test_list_show_export_delete(
    stored: tuple[Path, str, Simulation], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db, run, sim = stored
    assert main(["runs", "--db", str(db), "list"]) == 0
    out = capsys.readouterr().out
    assert run in out and "first" in out and "reset" in out and "3.000s" in out
    assert main(["runs", "--db", str(db), "show", run[:6], "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert (shown["id"], shown["steps"], shown["metrics"], len(shown["event_list"])) == (run, 3000, {"ise": 0.5}, 1)

    csv_path, doc_path, mat_path = tmp_path / "r.csv", tmp_path / "r.json", tmp_path / "r.mat"
    for path in (csv_path, doc_path, mat_path):
        assert main(["runs", "--db", str(db), "export", run, "--out", str(path)]) == 0
    assert csv_path.read_text() == _csv(sim.log)
    again = tmp_path / "again.csv"
    assert main(["simulate", "--replay", str(doc_path), "--out", str(again)]) == 0
    assert again.read_text() == csv_path.read_text()
    mat = scipy.io.loadmat(mat_path)
    assert np.array_equal(mat["theta1"].ravel(), sim.log[:, Lo.L_TH1])

    assert main(["runs", "--db", str(db), "rename", run, "kept"]) == 0
    assert main(["runs", "--db", str(db), "tag", run, "ref", "paper"]) == 0
    info = RunLibrary(db).get_run(run)
    assert (info["name"], info["tags"]) == ("kept", ["ref", "paper"])
    assert main(["runs", "--db", str(db), "delete", run]) == 0
    capsys.readouterr()
    assert main(["runs", "--db", str(db), "list", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["show", "zzzzzz"], "no such run"),
        (["show", "ab"], "no such run"),
        (["export", "RUN", "--out", "/nonexistent-folder/x.csv"], "--out"),
        (["export", "RUN", "--out", "x.txt"], "--format"),
        (["rename", "RUN", ""], "name"),
        (["tag", "RUN", "bad tag"], "tags[0]"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    stored: tuple[Path, str, Simulation], argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    db, run, _sim = stored
    argv = [run if a == "RUN" else a for a in argv]
    assert main(["runs", "--db", str(db), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_a_missing_library_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["runs", "--db", str(tmp_path / "none.sqlite"), "list"]) == 2
    assert "no run library" in capsys.readouterr().err
    assert not (tmp_path / "none.sqlite").exists()


def test_run_ids_never_look_like_options(monkeypatch: pytest.MonkeyPatch) -> None:
    """A run id starting with '-' was taken by argparse for an option (1 run in 32 failed
    ``runs export ID``): ids are drawn again until they start with a letter or a digit."""
    from sim_core.runlib import store

    draws = iter(["-abcdefghijk", "_bcdefghijkl", "Qbcdefghijkl"])
    monkeypatch.setattr(store.secrets, "token_urlsafe", lambda nbytes: next(draws))
    assert store.new_run_id() == "Qbcdefghijkl"
    monkeypatch.undo()
    ids = [store.new_run_id() for _ in range(2000)]
    assert all(len(i) == 12 and i[0] not in "-_" for i in ids) and len(set(ids)) == 2000
