"""A damaged run library: ``check`` names exactly the damaged runs (SQLite's integrity_check and the
codec's checksums), the others read as stored, delete clears the damage; ``iwip-lab runs`` on a
damaged or foreign file: one ``error:`` line, exit 2, no traceback (tests/core/damaged.py)."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from iwip_lab.cli.main import main
from sim_core.runlib import DamagedRunError, RunLibrary, RunLibraryError, UnknownRunError
from sim_core.runlib.damage import check, delete_damaged, readable_runs, verify_rows
from tests.core.damaged import Damaged, damaged_library

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def damaged(tmp_path: Path) -> Damaged:
    return damaged_library(tmp_path / "runs.sqlite")


def test_check_names_exactly_the_damaged_runs_and_deleting_them_clears_it(damaged: Damaged) -> None:
    report = check(damaged.path)
    assert set(report.damaged) == damaged.damaged and report.runs == len(damaged.csv)
    assert "checksum" in report.damaged[damaged.content]  # only the codec's checksum sees it
    assert "malformed" in report.damaged[damaged.page]  # SQLite sees a broken overflow chain
    assert report.sqlite and not report.clean  # integrity_check: the page's chain
    assert report.blocks == 2 * len(damaged.intact)
    lib = RunLibrary(damaged.path)
    for run in damaged.intact:
        verify_rows(lib, run)
    for run in sorted(damaged.damaged):
        with pytest.raises(DamagedRunError) as caught:
            verify_rows(lib, run)
        assert caught.value.run_id == run and f"run {run} is damaged" in caught.value.message
        lib.delete(run)
    lib.close()
    after = check(damaged.path)
    assert after.clean and after.runs == len(damaged.intact), after.lines()
    assert after.lines() == [f"{len(damaged.intact)} runs, {2 * len(damaged.intact)} blocks checked: clean"]


def test_a_damaged_row_is_left_out_of_the_listing_and_named(damaged: Damaged) -> None:
    hidden = damaged.intact[0]
    con = sqlite3.connect(damaged.path)
    with con:
        con.execute("UPDATE runs SET tags = '[\"cut' WHERE id = ?", (hidden,))
    con.close()
    lib = RunLibrary(damaged.path)
    with pytest.raises(ValueError):
        lib.list_runs()  # today's listing: one bad row and nothing is listed
    runs, bad = readable_runs(lib)
    lib.close()
    assert bad == [hidden] and sorted(r["id"] for r in runs) == sorted(set(damaged.csv) - {hidden})
    assert hidden in check(damaged.path).damaged


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    code = "import sys; from iwip_lab.cli.main import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_every_runs_command_on_a_damaged_or_foreign_file_is_one_error_line_and_exit_2(
    damaged: Damaged, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    foreign = tmp_path / "notes.sqlite"
    foreign.write_text("not a database\n" * 200)
    cut = tmp_path / "cut.sqlite"
    cut.write_bytes(damaged.path.read_bytes()[:100] + b"\0" * 8192)  # a header, then nothing of it
    db = str(damaged.path)
    out = str(tmp_path / "out")
    cases = [
        [db, "show", damaged.content],
        [db, "show", damaged.page, "--json"],
        [db, "export", damaged.content, "--out", out + ".csv"],
        [db, "export", damaged.page, "--out", out + ".mat"],
        [db, "check"],
    ]
    for path in (str(foreign), str(cut)):
        cases += [[path, *c] for c in (["list"], ["show", "abcd"], ["delete", "abcd"], ["check"])]
    for case in cases:
        assert main(["runs", "--db", *case]) == 2, case  # (a traceback would fail the test here)
        done = capsys.readouterr()
        if case[1] == "check":
            assert "damaged:" in done.out and done.err == ""
        else:
            assert done.err.startswith("error: ") and done.err.count("\n") == 1 and "damaged" in done.err, case
    assert not Path(out + ".csv").exists() and not Path(out + ".mat").exists()  # no part of a file


@pytest.mark.integration
def test_the_console_command_on_a_foreign_file_prints_no_traceback(tmp_path: Path) -> None:
    foreign = tmp_path / "notes.sqlite"
    foreign.write_text("not a database\n" * 200)
    done = _cli("runs", "--db", str(foreign), "list")
    assert done.returncode == 2 and done.stdout == ""
    assert (
        done.stderr == f"error: --db {foreign} is damaged or not a run library (SQLite: file is not a database); "
        "see `iwip-lab runs check`\n"
    )


def test_runs_check_lists_the_damage_and_delete_works_on_a_damaged_run(
    damaged: Damaged, capsys: pytest.CaptureFixture[str]
) -> None:
    db = str(damaged.path)
    assert main(["runs", "--db", db, "check"]) == 2
    lines = capsys.readouterr().out.splitlines()
    assert sorted(line.split()[2][:-1] for line in lines if line.startswith("damaged: run ")) == sorted(damaged.damaged)
    assert f"{len(damaged.damaged)} damaged runs" in lines[-1]
    for run in sorted(damaged.damaged):
        assert main(["runs", "--db", db, "delete", run]) == 0
    assert capsys.readouterr().out.splitlines() == [f"deleted run {run}" for run in sorted(damaged.damaged)]
    assert main(["runs", "--db", db, "list"]) == 0
    assert main(["runs", "--db", db, "check"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[-1] == f"{len(damaged.intact)} runs, {2 * len(damaged.intact)} blocks checked: clean"
    assert all(run in out for run in damaged.intact) and not any(run in out for run in damaged.damaged)


def test_delete_damaged_removes_a_run_piece_by_piece_and_refuses_a_recording_one(damaged: Damaged) -> None:
    assert delete_damaged(damaged.path, damaged.page) == 0  # every block row of it went
    lib = RunLibrary(damaged.path)
    recording = lib.begin_run(dt=1e-3, config={})
    assert sorted(r["id"] for r in lib.list_runs()) == sorted({*damaged.csv, recording} - {damaged.page})
    with pytest.raises(RunLibraryError, match="still being recorded"):
        delete_damaged(damaged.path, recording)
    with pytest.raises(UnknownRunError):
        delete_damaged(damaged.path, damaged.page)
    lib.close()
    assert set(check(damaged.path).damaged) == {damaged.content}  # the page's damage went with its run
