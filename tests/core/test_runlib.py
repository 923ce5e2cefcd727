"""The run library: exact round trips, ranges, replay of a stored run, the size bound, crash recovery."""

from __future__ import annotations

import io
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import zstandard

from sim_core import Simulation, replay
from sim_core.config.presets import load_preset
from sim_core.engine import layout as Lo
from sim_core.io.logcsv import write_csv
from sim_core.runlib import RunLibrary, RunLibraryError, UnknownRunError
from sim_core.runlib.codec import CodecError, decode_block, encode_block
from sim_core.runlib.store import BLOCK_ROWS, default_path


def _sim(steps: int, preset: str = "sim-s1-case1") -> Simulation:
    sim = Simulation(load_preset(preset).overrides, preset=preset)
    sim.step(steps // 2)
    sim.set({"controller.astw.mu": 0.02})
    sim.push(force=3.0)
    sim.step(steps - steps // 2)
    return sim


def _csv(log: np.ndarray) -> str:
    buf = io.StringIO()
    write_csv(log, buf)
    return buf.getvalue()


def test_blocks_round_trip_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    rows = rng.normal(size=(777, 6)) * 10.0 ** rng.integers(-300, 300, size=(777, 6))
    rows[3, 1], rows[5, 2], rows[7, 3], rows[:, 4] = np.nan, -np.inf, -0.0, 0.0
    rows[9, 5] = np.frombuffer(np.uint64(0x7FF8DEADBEEF0001).tobytes(), dtype=np.float64)[0]  # a NaN payload
    assert decode_block(encode_block(rows)).tobytes() == rows.tobytes()
    assert decode_block(encode_block(rows), [5, 0]).tobytes() == np.ascontiguousarray(rows[:, [5, 0]]).tobytes()


def _zlib_blob(rows: np.ndarray) -> bytes:
    """A block as the lab wrote it before Zstandard (magic IWC2), built here from the layout's text."""
    n, m = rows.shape
    parts = []
    for j in range(m):
        bits = np.ascontiguousarray(rows[:, j]).view("<u8")
        delta = np.concatenate([bits[:1], bits[1:] - bits[:-1]])
        parts.append(zlib.compress(delta.view(np.uint8).reshape(n, 8).T.tobytes(), 1))
    return struct.pack("<4sII", b"IWC2", n, m) + struct.pack(f"<{m}I", *map(len, parts)) + b"".join(parts)


def test_blocks_of_earlier_versions_still_read_and_a_corrupt_one_is_refused() -> None:
    log = _sim(3000).log[1000:3000]
    assert decode_block(_zlib_blob(log)).tobytes() == log.tobytes()
    blob = encode_block(log)
    assert blob[:4] == b"IWC3" and len(blob) < log.nbytes / 2  # a balancing run's log: over 2x smaller
    m = log.shape[1]
    first = struct.unpack_from("<I", blob, 12)[0]  # the first column's frame follows the m lengths
    assert zstandard.get_frame_parameters(blob[12 + 4 * m : 12 + 4 * m + first]).has_checksum  # as zlib's adler32
    corrupt = bytearray(blob)
    corrupt[len(blob) // 2] ^= 0xFF
    with pytest.raises(CodecError):
        decode_block(bytes(corrupt))


def test_a_stored_run_gives_back_its_rows_and_replays_to_the_same_csv(tmp_path: Path) -> None:
    sim = _sim(2 * BLOCK_ROWS + 123)
    lib = RunLibrary(tmp_path / "runs.sqlite")
    run = lib.begin_run(dt=sim.dt, config=sim.reset_config, preset=sim.preset, controller="astw", session="s")
    for a in (0, 1000, 5000):  # three checkpoints of unequal size
        b = {0: 1000, 1000: 5000, 5000: sim.k}[a]
        lib.append_rows(run, a, sim.log[a:b])
    lib.add_events(run, [e.to_json() for e in sim.events] + [{"step": 10, "t": 0.01, "kind": "control", "changes": {}}])
    assert lib.rows(run).tobytes() == sim.log.tobytes()
    assert np.array_equal(lib.rows(run, 4000, 4200, ["theta1", "t"]), sim.log[4000:4200][:, [Lo.L_TH1, Lo.L_T]])
    assert lib.rows(run, sim.k + 5).shape == (0, Lo.N_L)
    # not yet finished (as after a crash): the replay document is rebuilt from the stored config and events
    doc = lib.replay_document(run)
    assert [e["kind"] for e in doc["events"]] == ["set", "push"]
    assert _csv(replay(doc).log) == _csv(sim.log)
    lib.finish_run(run, reason="reset", metrics={"ise": 1.5, "none": float("nan")}, replay=sim.replay_document())
    info = lib.get_run(run)
    assert (info["state"], info["reason"], info["steps"], info["events"]) == ("stored", "reset", sim.k, 3)
    assert info["metrics"] == {"ise": 1.5, "none": None} and info["duration"] == pytest.approx(sim.t)
    assert lib.replay_document(run) == sim.replay_document()
    with pytest.raises(RunLibraryError, match="finished"):
        lib.append_rows(run, sim.k, sim.log[:1])


def test_refusals_name_the_field(tmp_path: Path) -> None:
    lib = RunLibrary(tmp_path / "runs.sqlite")
    run = lib.begin_run(dt=1e-3, config={})
    with pytest.raises(RunLibraryError) as exc:
        lib.append_rows(run, 5, np.zeros((3, Lo.N_L)))  # a gap
    assert exc.value.field == "first_step"
    with pytest.raises(RunLibraryError) as exc:
        lib.append_rows(run, 0, np.zeros((3, 4)))
    assert exc.value.field == "rows"
    for bad in ("", " ", "x" * 201, "a\nb", 3):
        with pytest.raises(RunLibraryError) as exc:
            lib.rename(run, bad)  # type: ignore[arg-type]
        assert exc.value.field == "name"
    for tags, field in ((["ok", "bad tag"], "tags[1]"), ("notalist", "tags"), (["t"] * 33, "tags")):
        with pytest.raises(RunLibraryError) as exc:
            lib.tag(run, tags)
        assert exc.value.field == field
    with pytest.raises(RunLibraryError) as exc:
        lib.finish_run(run, reason="bored")
    assert exc.value.field == "reason"
    with pytest.raises(RunLibraryError, match="still being recorded"):
        lib.delete(run)
    with pytest.raises(UnknownRunError):
        lib.get_run("nope")
    lib.rename(run, "  my run ")
    lib.tag(run, ["a", "b", "a"])
    assert (lib.get_run(run)["name"], lib.get_run(run)["tags"]) == ("my run", ["a", "b"])


def test_visibility_by_owner(tmp_path: Path) -> None:
    lib = RunLibrary(tmp_path / "runs.sqlite")
    mine = lib.begin_run(dt=1e-3, config={}, owner="alice")
    public = lib.begin_run(dt=1e-3, config={})
    lib.begin_run(dt=1e-3, config={}, owner="bob")
    assert {r["id"] for r in lib.list_runs(visible_to="alice")} == {mine, public}
    assert len(lib.list_runs()) == 3
    with pytest.raises(UnknownRunError):
        lib.get_run(mine, visible_to="bob")


def test_the_size_bound_deletes_the_oldest_stored_runs_then_trims_live_ones(tmp_path: Path) -> None:
    sim = _sim(3 * BLOCK_ROWS)
    lib = RunLibrary(tmp_path / "runs.sqlite")
    ids = []
    for _ in range(3):
        run = lib.begin_run(dt=sim.dt, config=sim.reset_config)
        lib.append_rows(run, 0, sim.log)
        lib.finish_run(run, reason="reset")
        ids.append(run)
    one = lib.get_run(ids[0])["bytes"]
    lib.max_bytes = int(2.5 * one)
    assert lib.prune() == [ids[0]]
    assert [r["id"] for r in lib.list_runs()] == ids[:0:-1] and lib.total_bytes() <= lib.max_bytes
    live = lib.begin_run(dt=sim.dt, config=sim.reset_config)
    lib.append_rows(live, 0, sim.log)
    assert lib.prune() == [ids[1]]  # stored runs go first, the live run stays
    lib.max_bytes = one // 2  # now the live run alone is too big: its oldest blocks go
    assert lib.prune() == [ids[2]]
    info = lib.get_run(live)
    assert lib.total_bytes() <= lib.max_bytes and info["first_step"] % BLOCK_ROWS == 0 and info["first_step"] > 0
    assert lib.rows(live).tobytes() == sim.log[info["first_step"] :].tobytes()


def test_recover_marks_runs_of_dead_processes_interrupted(tmp_path: Path) -> None:
    path = tmp_path / "runs.sqlite"
    lib = RunLibrary(path)
    dead = lib.begin_run(dt=1e-3, config={})
    lib.append_rows(dead, 0, np.ones((10, Lo.N_L)))
    alive = lib.begin_run(dt=1e-3, config={})
    con = lib._con()
    with con:
        con.execute("UPDATE runs SET pid = ? WHERE id = ?", (2**22 + 12345, dead))  # beyond pid_max: no such process
        con.execute("UPDATE runs SET pid = ? WHERE id = ?", (os.getppid(), alive))  # a live process's run
    lib.close()
    again = RunLibrary(path)
    assert again.recover() == [dead]
    assert (again.get_run(dead)["reason"], again.get_run(dead)["steps"]) == ("interrupted", 10)
    assert again.get_run(alive)["state"] == "recording"


def test_the_default_file_is_under_the_data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path / "d"))
    assert default_path() == tmp_path / "d" / "runs.sqlite"
    lib = RunLibrary()
    assert lib.path.exists()
    assert lib._con().execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_states_are_kept_per_step_newest_first_and_go_with_their_run(tmp_path: Path) -> None:
    lib = RunLibrary(tmp_path / "runs.sqlite")
    sim = _sim(800)
    run_id = lib.begin_run(dt=sim.dt, config=sim.reset_config, preset=sim.preset)
    lib.append_rows(run_id, 0, sim.log)
    state = sim.capture_state()
    assert state is not None
    lib.add_state(run_id, 400, 1, b"older")
    lib.add_state(run_id, 800, 1, b"first")
    lib.add_state(run_id, 800, 2, state.encode())  # the same step again: the newer record wins
    assert [(s, n) for s, n, _r in lib.iter_states(run_id)] == [(800, 2), (400, 1)]
    assert [s for s, _n, _r in lib.iter_states(run_id, 799)] == [400]
    assert next(lib.iter_states(run_id))[2] == state.encode()
    lib.finish_run(run_id, reason="finished", replay=sim.replay_document())
    with pytest.raises(RunLibraryError):
        lib.add_state(run_id, 900, 2, b"late")
    with pytest.raises(UnknownRunError):
        lib.add_state("nope", 0, 0, b"")
    lib.delete(run_id)
    assert list(lib.iter_states(run_id)) == []
    lib.close()
