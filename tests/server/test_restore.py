"""A lab process that starts gives back the sessions a dead predecessor left recording (server/runs/restore.py).

Sessions run on a fake clock and checkpoint; the store is closed without archiving anything,
as ``kill -9`` leaves it; a new manager and store on the same library restore them: same id
and owner (still private), rows equal byte for byte to what the library holds and to the
original run's, paused with the note, recording on as the same run (which a headless replay
of its document repeats byte for byte). Corrupt and foreign runs are skipped with a log
line; long runs come back from their last window or not at all; no library, no restore.
"""

from __future__ import annotations

import logging
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from server.auth.privacy import Access, new_secret
from server.realtime.schedule import tick_all
from server.runs.recorder import RunStore, whole_run
from server.runs.restore import CHUNK, HANDED_OVER_NOTE, NOTE, WINDOW_NOTE, restore_sessions
from server.sessions.manager import DEFAULT_ID, SessionManager
from server.sessions.scenario import build_simulation
from server.settings import Settings
from sim_core import replay
from sim_core.engine import layout as Lo
from sim_core.runlib import RunLibrary

from .helpers import lab_settings
from .test_units import FakeClock

DEAD_PID = 2**22 + 12345  # beyond pid_max: no such process
TICK = 0.05  # s of wall clock per tick of the fake clock (50 control steps at 1 ms)


def _settings(tmp_path: Path, **overrides: Any) -> Settings:
    return lab_settings(
        runlib_path=str(tmp_path / "runs.sqlite"), runlib_checkpoint=1.0, resync_threshold=1.0, **overrides
    )


def _run(manager: SessionManager, clock: FakeClock, seconds: float) -> None:
    for _ in range(round(seconds / TICK)):
        clock.now += TICK
        tick_all(manager)


def _crash(runs: RunStore) -> None:
    """What kill -9 leaves: what the writer took is committed, nothing archived, the process gone."""
    assert runs.flush(timeout=30)
    runs.close()
    with sqlite3.connect(runs.library.path) as con:
        con.execute("UPDATE runs SET pid = ? WHERE state = 'recording'", (DEAD_PID,))


def _lab(settings: Settings) -> tuple[SessionManager, Access, RunStore, FakeClock]:
    runs = RunStore(settings)
    clock = FakeClock()
    manager = SessionManager(settings, clock=clock, runs=runs)
    return manager, Access(manager), runs, clock


@pytest.mark.parametrize("states", ["stored", "older lab"])
def test_sessions_come_back_with_their_id_owner_rows_and_run_after_a_crash(tmp_path: Path, states: str) -> None:
    """From the last state the checkpoints stored, or from t = 0 for a library written by the
    previous schema (no states table): the same session, rows, and run going on exactly."""
    settings = _settings(tmp_path)
    manager, access, runs, clock = _lab(settings)
    alice, bob = new_secret(), new_secret()
    mine = manager.create(start=True)
    access.claim(mine.id, alice)
    _run(manager, clock, 0.5)
    mine.set_params({"controller.astw.alpha1": 1.5 * float(mine.sim.config["controller.astw.alpha1"])})
    mine.push(force=3.0, duration=0.05)
    _run(manager, clock, 2.1)  # checkpoints at 1 s and 2 s of wall clock
    shared = manager.get(DEFAULT_ID)
    shared.control("step", steps=700)  # the default session (public) has a run too
    _run(manager, clock, 1.0)  # one more checkpoint, then rows the crash loses:
    assert runs.flush(timeout=30)
    stored = {DEFAULT_ID: 700, mine.id: runs.library.get_run(mine.run_id() or "")["steps"]}
    _run(manager, clock, 0.3)
    assert mine.sim.k > stored[mine.id] > 2000
    original = np.array(mine.sim.log[: stored[mine.id]])  # every row is in memory (10 min window)
    shared_run, mine_run = shared.run_id(), mine.run_id()
    assert shared_run is not None and mine_run is not None  # both sessions are recording
    run_ids = {DEFAULT_ID: shared_run, mine.id: mine_run}
    _crash(runs)
    if states == "older lab":
        with sqlite3.connect(runs.library.path) as con:
            con.execute("DROP TABLE states")

    manager2, access2, runs2, _clock2 = _lab(settings)
    assert sorted(runs2.recovered) == sorted(run_ids.values())
    library_rows = {sid: runs2.library.rows(run) for sid, run in run_ids.items() if run is not None}
    report = restore_sessions(manager2, access2)
    assert sorted(r.session for r in report.restored) == sorted(run_ids) and report.skipped == []
    starts = {r.session: r.from_step for r in report.restored}
    if states == "older lab":
        assert starts == {DEFAULT_ID: 0, mine.id: 0}
    else:  # the last checkpoint's state: nothing left to re-simulate
        assert starts == stored
    for sid, steps in stored.items():
        back = manager2.get(sid)
        assert back.state == "paused" and back.sim.k == steps
        assert back.reason == NOTE.format(t=steps * back.sim.dt)
        assert back.run_id() == run_ids[sid]  # recording on as the same run
        latest = back.latest_row()  # (the 3D view's row: the run's newest, in memory)
        assert (
            latest is not None
            and np.array([latest[c] for c in Lo.COLUMNS]).tobytes() == library_rows[sid][-1].tobytes()
        )
        rows, _dt = whole_run(back, max_bytes=2**30)
        assert rows.tobytes() == library_rows[sid].tobytes()
        info = runs2.library.get_run(run_ids[sid] or "")
        assert info["state"] == "recording" and info["reason"] is None
    back = manager2.get(mine.id)
    assert back.owner == alice and access2.is_creator(mine.id, alice)
    assert not access2.allowed(mine.id, bob)  # still private
    assert access2.allowed(DEFAULT_ID, bob) and manager2.get(DEFAULT_ID).owner is None
    assert library_rows[mine.id].tobytes() == original.tobytes()  # what the crashed run had stepped
    assert [e["kind"] for e in back.sim.replay_document()["events"]] == ["set", "push"]
    _run(manager2, _clock2, TICK)  # (published with the next batch)
    assert back.sim.k == stored[mine.id] and back.past_events(100)[-1]["changes"] == {
        "action": "restore",
        "reason": back.reason,
    }

    back.control("start")  # the run goes on, recorded in the same run
    _run(manager2, _clock2, 1.2)
    back.control("pause")
    back.archive("finished")
    assert runs2.flush(timeout=30)
    doc = runs2.library.replay_document(run_ids[mine.id] or "")
    assert doc["steps"] == back.sim.k > stored[mine.id]
    assert runs2.library.rows(run_ids[mine.id] or "").tobytes() == replay(doc).log.tobytes()
    runs2.close()


def test_a_run_longer_than_the_window_comes_back_from_its_last_window_and_one_too_long_not_at_all(
    tmp_path: Path,
) -> None:
    """restore_max_time bounds what a restart re-simulates: a 2.1 s run with its stored states
    (re-simulated from the last) comes back, the same run without states (an older lab's,
    re-simulated from t = 0) does not."""
    settings = _settings(tmp_path, log_window=0.5, restore_max_time=2.0, default_session=False)
    manager, _access, runs, clock = _lab(settings)
    windowed, too_long, long_with_states = manager.create(start=True), manager.create(), manager.create()
    _run(manager, clock, 1.6)
    windowed.control("pause")
    too_long.control("step", steps=2100)  # 2.1 s > restore_max_time
    long_with_states.control("step", steps=2100)
    _run(manager, clock, 1.1)
    ids = {s.id: s.run_id() for s in (windowed, too_long, long_with_states)}
    _crash(runs)
    with sqlite3.connect(runs.library.path) as con:
        con.execute("DELETE FROM states WHERE run_id = ?", (ids[too_long.id],))

    manager2, access2, runs2, _clock2 = _lab(settings)
    stored = runs2.library.rows(ids[windowed.id] or "")
    report = restore_sessions(manager2, access2)
    assert sorted(r.session for r in report.restored) == sorted([windowed.id, long_with_states.id])
    assert manager2.get(long_with_states.id).sim.k == 2100
    assert report.skipped == [
        (ids[too_long.id], "its 2.100 s are more than the 2 s a restart re-simulates (IWIP_RESTORE_MAX_TIME)")
    ]
    assert manager2.find(too_long.id) is None
    assert runs2.library.get_run(ids[too_long.id] or "")["reason"] == "interrupted"  # in the runs drawer
    back = manager2.get(windowed.id)
    assert back.sim.log_start > 0 and back.sim.log.shape[0] <= 500 + CHUNK  # the window (0.5 s) and a chunk
    assert back.reason == NOTE.format(t=back.sim.t) + WINDOW_NOTE.format(t=back.sim.log_start * back.sim.dt)
    rows, _dt = whole_run(back, max_bytes=2**30)  # the older rows through the library
    assert rows.tobytes() == stored.tobytes() and rows.shape[0] == back.sim.k
    runs2.close()


def test_corrupt_and_foreign_runs_are_skipped_with_a_log_line(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    settings = _settings(tmp_path, default_session=False)
    manager, _access, runs, clock = _lab(settings)
    good, bad_row, bad_config, bad_owner = (manager.create(start=True) for _ in range(4))
    _run(manager, clock, 1.1)
    ids = {s.id: s.run_id() or "" for s in (good, bad_row, bad_config, bad_owner)}
    _crash(runs)
    lib = RunLibrary(tmp_path / "runs.sqlite")
    block = lib.rows(ids[bad_row.id], 0, 4096)
    block[100, Lo.L_TAU] += 1e-12  # one stored value that the run never made
    with sqlite3.connect(tmp_path / "runs.sqlite") as con:
        # its stored states damaged: it is re-simulated from t = 0, and compared from there
        con.execute("UPDATE states SET data = X'00' WHERE run_id = ?", (ids[bad_row.id],))
        con.execute("DELETE FROM blocks WHERE run_id = ? AND first_step = 0", (ids[bad_row.id],))
        con.execute("UPDATE runs SET steps = 0, bytes = 0 WHERE id = ?", (ids[bad_row.id],))
        con.execute('UPDATE runs SET config = \'{"sim.dt": "soon"}\' WHERE id = ?', (ids[bad_config.id],))
        con.execute("UPDATE runs SET owner = 'x; DROP' WHERE id = ?", (ids[bad_owner.id],))
    lib.append_rows(ids[bad_row.id], 0, block)
    lib.close()

    manager2, access2, runs2, _clock2 = _lab(settings)
    with caplog.at_level(logging.WARNING, logger="iwip.server"):
        report = restore_sessions(manager2, access2)
    assert [r.session for r in report.restored] == [good.id]
    why = dict(report.skipped)
    assert why[ids[bad_row.id]] == "its stored row of step 100 differs from the re-simulated one"
    assert why[ids[bad_config.id]].startswith("ConfigError: sim.dt")
    assert why[ids[bad_owner.id]] == "its owner is not a browser identity"
    for run_id, text in why.items():
        assert f"run {run_id} not restored: {text}" in caplog.messages
        assert runs2.library.get_run(run_id)["reason"] == "interrupted"  # untouched
    assert manager2.ids() == [good.id]
    runs2.close()


def test_without_a_run_library_or_a_dead_process_nothing_is_restored(tmp_path: Path) -> None:
    settings = _settings(tmp_path)
    manager, _access, runs, clock = _lab(settings)
    manager.create("mine", start=True)
    _run(manager, clock, 1.1)
    assert runs.flush(timeout=30)
    twin, access2, runs2, _clock2 = _lab(settings)  # a second store in this (living) process
    run_id = _first_run(tmp_path)
    assert restore_sessions(twin, access2).skipped == [(run_id, "it was recorded by this process, which is alive")]
    assert twin.find("mine") is None
    runs2.close()
    runs.close()
    plain = SessionManager(settings, clock=FakeClock(), runs=None)  # IWIP_RUNLIB=0
    report = restore_sessions(plain, Access(plain))
    assert report.restored == [] and report.skipped == [] and plain.ids() == [DEFAULT_ID]


def _first_run(tmp_path: Path) -> str:
    with sqlite3.connect(tmp_path / "runs.sqlite") as con:
        run_id: str = con.execute("SELECT id FROM runs").fetchone()[0]
    return run_id


def test_no_more_sessions_are_re_simulated_than_the_lab_may_hold_the_newest_first(tmp_path: Path) -> None:
    manager, _access, runs, clock = _lab(_settings(tmp_path, default_session=False))
    made = []
    for _ in range(3):
        made.append(manager.create(start=True))
        _run(manager, clock, 1.1)  # each run begins a checkpoint later than the one before
    ids = [s.run_id() for s in made]
    _crash(runs)
    manager2, access2, runs2, _clock2 = _lab(_settings(tmp_path, default_session=False, max_sessions=2))
    report = restore_sessions(manager2, access2)
    assert sorted(manager2.ids()) == sorted(s.id for s in made[1:])
    assert report.skipped == [(ids[0], "more interrupted sessions than IWIP_MAX_SESSIONS = 2")]
    runs2.close()


def test_the_speed_factor_and_the_preset_variant_come_back(tmp_path: Path) -> None:
    settings = _settings(tmp_path, default_session=False)
    manager, _access, runs, clock = _lab(settings)
    varied, fast = manager.create(start=True), manager.create(start=True)
    sim = build_simulation("sim-s1-case1", None, reading=None, variant=2)
    varied.control("start", new_sim=sim, variant=2, changes={"action": "start", "variant": 2})
    varied.control("start", speed=0.5, changes={"action": "start", "speed": 0.5})
    fast.control("start", speed=2.0, changes={"action": "start", "speed": 2.0})
    fast.control("reset")  # a new run: its first event names the speed still in force
    fast.control("start")
    _run(manager, clock, 1.1)
    assert fast.past_events(100)[0]["changes"] == {"action": "reset", "speed": 2.0}
    ids = {s.id: s.run_id() for s in (varied, fast)}
    _crash(runs)

    manager2, access2, runs2, _clock2 = _lab(settings)
    report = restore_sessions(manager2, access2)
    assert sorted(r.session for r in report.restored) == sorted(ids)
    back_varied, back_fast = manager2.get(varied.id), manager2.get(fast.id)
    assert (back_varied.variant, back_varied.pacer.speed) == (2, 0.5)
    assert (back_fast.variant, back_fast.pacer.speed) == (None, 2.0)
    assert back_varied.info()["variant"] == 2 and back_varied.status()["speed"] == 0.5
    assert back_varied.info()["preset_config"] == varied.info()["preset_config"]
    runs2.close()


def test_the_browsers_that_joined_by_the_share_link_are_members_again_and_a_revoked_one_is_not(
    tmp_path: Path,
) -> None:
    settings = _settings(tmp_path, default_session=False)
    manager, access, runs, clock = _lab(settings)
    alice, bob, carol, dave = (new_secret() for _ in range(4))
    shared, revoked = manager.create(start=True), manager.create(start=True)
    for session in (shared, revoked):
        access.claim(session.id, alice)
    key = access.share_key(shared.id)
    assert access.join(shared.id, bob, key) and access.join(shared.id, carol, key)
    assert access.join(revoked.id, dave, access.share_key(revoked.id))
    _run(manager, clock, 1.1)  # a checkpoint records the members of both
    access.revoke(revoked.id)  # dave is out: the next checkpoint says so
    _run(manager, clock, 1.1)
    _crash(runs)

    manager2, access2, runs2, _clock2 = _lab(settings)
    report = restore_sessions(manager2, access2)
    assert sorted(r.session for r in report.restored) == sorted([shared.id, revoked.id])
    assert access2.allowed(shared.id, bob) and access2.allowed(shared.id, carol) and access2.allowed(shared.id, alice)
    assert not access2.allowed(shared.id, dave) and not access2.allowed(revoked.id, dave)
    assert access2.is_creator(shared.id, alice) and not access2.is_creator(shared.id, bob)
    erin = new_secret()  # a browser that clicks the link posted before the restart
    assert access2.join(shared.id, erin, key) and access2.allowed(shared.id, erin)
    assert access2.share_key(shared.id) == key  # the same link as before
    assert not access2.join(revoked.id, erin, key) and not access2.allowed(revoked.id, erin)
    runs2.close()


def _one_shared_session(tmp_path: Path) -> tuple[Settings, str, str, str, str]:
    """A private session of alice's, shared (bob joined), recorded past a checkpoint, then the
    crash: (settings, session id, run id, alice, key)."""
    settings = _settings(tmp_path, default_session=False)
    manager, access, runs, clock = _lab(settings)
    alice, bob = new_secret(), new_secret()
    session = manager.create(start=True)
    access.claim(session.id, alice)
    key = access.share_key(session.id)
    assert access.join(session.id, bob, key)
    _run(manager, clock, 1.1)
    run_id = session.run_id() or ""
    _crash(runs)
    return settings, session.id, run_id, alice, key


def test_a_key_revoked_after_a_restore_stays_revoked_after_the_next_restart(tmp_path: Path) -> None:
    settings, sid, run_id, alice, key = _one_shared_session(tmp_path)
    manager2, access2, runs2, _clock2 = _lab(settings)
    assert [r.session for r in restore_sessions(manager2, access2).restored] == [sid]
    carol, dave = new_secret(), new_secret()
    assert access2.join(sid, carol, key)  # the old link joins after the first restart
    access2.revoke(sid)  # on the paused restored session, and no checkpoint after it: written at once
    assert not access2.join(sid, dave, key)
    _crash(runs2)

    manager3, access3, runs3, _clock3 = _lab(settings)
    assert [r.session for r in restore_sessions(manager3, access3).restored] == [sid]
    assert not access3.join(sid, dave, key) and not access3.allowed(sid, dave)
    assert not access3.allowed(sid, carol) and access3.allowed(sid, alice)  # the revoke removed the members too
    assert runs3.library.share_key(run_id) is None and runs3.library.members(run_id) == []
    fresh = access3.share_key(sid)  # sharing again makes a new key, kept for the next restart
    assert fresh != key
    assert runs3.flush(timeout=30) and runs3.library.share_key(run_id) == fresh
    runs3.close()


def test_a_library_file_without_the_key_column_opens_and_its_sessions_come_back_without_a_key(tmp_path: Path) -> None:
    settings, sid, run_id, alice, key = _one_shared_session(tmp_path)
    with sqlite3.connect(tmp_path / "runs.sqlite") as con:  # what a lab before the share key wrote
        con.execute("ALTER TABLE runs DROP COLUMN share_key")

    manager2, access2, runs2, _clock2 = _lab(settings)
    assert [r.session for r in restore_sessions(manager2, access2).restored] == [sid]
    assert access2.is_creator(sid, alice) and len(manager2.get(sid).members) == 1  # bob, as schema 1 kept him
    assert not access2.join(sid, new_secret(), key)  # no key came back: that link was never kept
    assert runs2.library.share_key(run_id) is None
    with sqlite3.connect(tmp_path / "runs.sqlite") as con:  # the column is back; an older lab still reads schema 1
        assert con.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() == ("1",)
        assert "share_key" in [c[1] for c in con.execute("PRAGMA table_info(runs)")]
    runs2.close()


def test_a_malformed_stored_share_key_skips_the_run_saying_so_without_the_value(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    settings, sid, run_id, _alice, _key = _one_shared_session(tmp_path)
    bad = "not-a-key-" + new_secret()  # 32 characters: no key this lab makes
    with sqlite3.connect(tmp_path / "runs.sqlite") as con:
        con.execute("UPDATE runs SET share_key = ? WHERE id = ?", (bad, run_id))

    manager2, access2, runs2, _clock2 = _lab(settings)
    with caplog.at_level(logging.WARNING, logger="iwip.server"):
        report = restore_sessions(manager2, access2)
    assert report.restored == [] and report.skipped == [(run_id, "its share key is not one this lab makes")]
    assert f"run {run_id} not restored: its share key is not one this lab makes" in caplog.messages
    assert not any(bad in m for m in caplog.messages) and manager2.find(sid) is None
    assert runs2.library.get_run(run_id)["reason"] == "interrupted"
    assert runs2.library.share_key(run_id) is None  # a run not given back keeps no key
    runs2.close()


def test_a_restored_session_says_rows_were_lost_only_when_they_were(tmp_path: Path) -> None:
    """One session handed over by a clean stop (``close(keep_run=True)``: every row written), one
    left by a crash after its last checkpoint: the first comes back with every step it had and
    says none was lost, the second with its checkpoint's steps and the note that rows were."""
    settings = _settings(tmp_path, default_session=False)
    manager, _access, runs, clock = _lab(settings)
    handed, crashed = manager.create(start=True), manager.create(start=True)
    _run(manager, clock, 2.1)  # checkpoints at 1 s and 2 s of wall clock,
    assert runs.flush(timeout=30)
    _run(manager, clock, 0.3)  # then rows no checkpoint took yet
    handed_steps = handed.sim.k
    crashed_run = crashed.run_id() or ""
    assert runs.library.get_run(crashed_run)["steps"] < crashed.sim.k  # the crash loses these
    handed.close("server shutting down", keep_run=True)  # what Schedule.stop(keep_runs=True) does
    assert runs.flush(timeout=30)
    runs.close()
    with sqlite3.connect(runs.library.path) as con:  # both processes gone: one stopped, one killed
        con.execute("UPDATE runs SET pid = ? WHERE state = 'recording'", (DEAD_PID,))

    manager2, access2, runs2, _clock2 = _lab(settings)
    stored = runs2.library.get_run(crashed_run)["steps"]
    report = restore_sessions(manager2, access2)
    assert sorted(r.session for r in report.restored) == sorted([handed.id, crashed.id]), report.skipped
    back = manager2.get(handed.id)
    assert back.sim.k == handed_steps and back.reason == HANDED_OVER_NOTE.format(t=back.sim.t)
    assert "lost" not in (back.reason or "")
    other = manager2.get(crashed.id)
    assert other.sim.k == stored and other.reason == NOTE.format(t=other.sim.t)
    runs2.close()
