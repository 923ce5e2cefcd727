"""The lockstep's third call (server/streaming/frames.py): every frame a client receives is, byte for byte,
the frame the old path (``Session._flush``: a Batch encoded per view) sends, tick by tick, for
several sessions and views (columns, max_rate decimation, float32/float64, clients sharing a
view), a client whose queue is full (dropped batches, ``missed``), batches with events and a
JSON client (which fall back to ``_flush``), a paused session's heartbeats, a diverged run,
what a session's frames' plan holds changing (a client with another view comes and goes, a
note, a fall), and a client reading every fifth tick (its first queued frame still holds the
buffer its tick wrote while later ticks write theirs; with one buffer only, the later ticks'
frames are copied out), every session recorded in a run library with frequent checkpoints;
and a checkpoint due with a batch leaves the batch to the frames call.
Driven on a fake clock (no waiting)."""

from __future__ import annotations

import asyncio
import contextlib
import tempfile
from collections.abc import Iterator
from typing import Any
from unittest import mock

import numpy as np
import pytest

from server.realtime import lockstep
from server.runs.recorder import RunStore
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from server.streaming import frames
from server.streaming.queue import Batch, Close, Frame, Subscriber
from server.streaming.view import parse_view

from .helpers import lab_settings
from .test_loop_units import FakeClock

PAGE = parse_view({"format": ["binary"], "columns": ["t,theta1,theta2_dot,tau"], "max_rate": ["1000"]})
SLOW64 = parse_view({"format": ["binary"], "columns": ["t,theta1"], "max_rate": ["60"]})
ALL32 = parse_view({"format": ["binary"], "dtype": ["float32"], "max_rate": ["250"]})
JSON = parse_view({"columns": ["t,theta1"], "max_rate": ["100"]})
TICKS = 150
QUEUE = 4  # batches a client's queue holds: the unread client's fills up at once


def _drive(new_path: bool) -> tuple[list[list[tuple[str, str | bytes]]], dict[str, int]]:
    """The scripted run; per tick, every (client, frame) the clients read; and how many queued
    items were Frames (the new path) and Batches (``_flush``), how many Frames read held a
    tick's buffer ("shared"; "late": the lazy client's) or a copy of a tick's frames ("copied")."""
    clock = FakeClock()
    scratch = tempfile.TemporaryDirectory(prefix="iwip-frames-")
    settings = lab_settings(
        default_session=False,
        client_queue=QUEUE,
        runlib_path=f"{scratch.name}/runs.sqlite",
        runlib_checkpoint=0.25,  # s of (fake) wall clock: a checkpoint every 15 ticks, a batch due on some
    )
    runs = RunStore(settings)
    manager = SessionManager(settings, clock=clock, runs=runs)
    loop = asyncio.new_event_loop()
    kinds = {"frame": 0, "batch": 0, "shared": 0, "late": 0, "copied": 0, "checkpoints": 0}
    ticks: list[list[tuple[str, str | bytes]]] = []
    checkpoint = Session._checkpoint

    def counted(session: Session, now: float, mirror: bool = False) -> None:
        kinds["checkpoints"] += 1
        checkpoint(session, now, mirror=mirror)

    try:
        plain = manager.create("plain", preset="sim-s1-case1", start=True)
        views = manager.create("views", preset="exp2-stw", start=True)  # dt 6 ms
        paused = manager.create("paused", preset="sim-s1-case1")  # heartbeats, started later
        mixed = manager.create("mixed", preset="sim-s1-case1", start=True)  # a JSON client: _flush
        diverges = manager.create("diverges", preset="sim-s1-case1", start=True)
        manager.create("alone", preset="sim-s1-case1", start=True)  # no client
        falls = manager.create("falls", preset="sim-s1-case1", start=True)  # falls, then comes and goes
        clients: dict[str, Subscriber] = {}
        for name, session, view in (
            ("plain", plain, PAGE),
            ("plain-too", plain, PAGE),  # shares the frames of the view
            ("plain-slow", plain, SLOW64),
            ("plain-lazy", plain, SLOW64),  # shares plain-slow's frames, reads every fifth tick
            ("views-32", views, ALL32),
            ("views-64", views, SLOW64),
            ("views-unread", views, PAGE),  # its queue stays full: oldest dropped, missed counted
            ("paused", paused, PAGE),
            ("mixed-bin", mixed, PAGE),
            ("mixed-json", mixed, JSON),
            ("diverges", diverges, ALL32),
            ("falls", falls, PAGE),
        ):
            clients[name] = session.subscribe(loop, False, view)[0]

        def read(name: str, sub: Subscriber) -> list[tuple[str, str | bytes]]:
            got = []
            while sub.pending():
                item = loop.run_until_complete(sub.get())
                assert not isinstance(item, Close)
                if isinstance(item, Frame):
                    kinds["frame"] += 1
                    if isinstance(item.data, memoryview):
                        kinds["shared"] += 1
                        kinds["late"] += name == "plain-lazy"
                    elif len(item.data) > item.end - item.start:
                        kinds["copied"] += 1
                elif isinstance(item, Batch):
                    kinds["batch"] += 1
                got.append((name, sub.render(item)))
            return got

        old = mock.patch.object(frames.FrameWriter, "write", lambda self, sessions, due, *args: due)  # all: _flush
        with contextlib.nullcontext() if new_path else old, mock.patch.object(Session, "_checkpoint", counted):
            for tick in range(TICKS):
                if tick == 20:
                    plain.set_params(
                        {"controller.astw.alpha1": 2.0 * float(plain.sim.config["controller.astw.alpha1"])}
                    )
                    views.push(force=2.0)  # an event in the next batch: _flush
                    diverges.set_params({"controller.name": "none", "sim.theta1_limit": 0.1})
                if tick == 5:
                    falls.set_params({"controller.name": "none"})
                if tick == 30:  # a client with another view comes (the plan's views and clients change) ...
                    clients["plain-late"] = plain.subscribe(loop, False, ALL32)[0]
                if tick == 50:  # ... and goes
                    plain.unsubscribe(clients.pop("plain-late"))
                if tick == 60:
                    falls.pause("a note")  # the trailer's state and reason change ...
                if tick == 62:
                    with falls.lock:  # ... and its reason alone, as resume_run sets it (heartbeats from here)
                        falls.note = "another note"
                if tick == 140:
                    falls.control("start")
                if tick == 70:
                    paused.control("start")
                if tick == 110:
                    plain.control("pause")  # heartbeats from here on
                clock.now += 1 / 60
                manager.tick_all(jitter=0.001)
                seen: list[tuple[str, str | bytes]] = []
                for name, sub in clients.items():
                    if name == "views-unread" and tick < TICKS - 1:
                        continue
                    if name == "plain-lazy" and tick % 5 and tick < TICKS - 1:
                        continue
                    seen.extend(read(name, sub))
                ticks.append(seen)
        assert diverges.state == "diverged" and paused.state == "running" and plain.state == "paused"
        assert falls.fallen.fallen and falls.state == "running"
    finally:
        loop.close()
        runs.close()
        scratch.cleanup()
    return ticks, kinds


@pytest.fixture(scope="module")
def both() -> Iterator[tuple[Any, Any]]:
    lockstep.warm()  # (as the server's start does)
    yield _drive(True), _drive(False)


@pytest.fixture(scope="module")
def one_buffer() -> Any:
    lockstep.warm()
    with mock.patch.object(frames, "SHARED_BUFFERS", 1):  # held by the lazy client: the next ticks copy
        return _drive(True)


def test_the_warmed_call_is_the_one_the_ticks_use(both: Any) -> None:
    assert len(frames._write_due.signatures) == 1  # no tick compiled another


def test_the_new_path_sends_the_old_paths_frames_byte_for_byte_tick_by_tick(both: Any) -> None:
    (new, kinds_new), (old, kinds_old) = both
    assert kinds_old["frame"] == 0 and kinds_old["batch"] > 300
    assert kinds_new["frame"] > 0.6 * kinds_old["batch"]  # most batches took the new path
    assert kinds_new["batch"] > 10  # and the fall-backs did happen (events, the JSON client's session)
    assert kinds_new["frame"] + kinds_new["batch"] == kinds_old["batch"]
    assert len(new) == len(old) == TICKS
    for tick, (a, b) in enumerate(zip(new, old, strict=True)):
        assert [name for name, _ in a] == [name for name, _ in b], tick
        for (name, x), (_, y) in zip(a, b, strict=True):
            assert x == y, (tick, name)


def test_the_full_queue_dropped_the_oldest_frames_and_counted_their_rows(both: Any) -> None:
    (new, _), _ = both
    unread = [frame for name, frame in new[-1] if name == "views-unread"]
    assert len(unread) == QUEUE
    missed = [int.from_bytes(f[32:40], "little") for f in unread if isinstance(f, bytes)]
    first = [int.from_bytes(f[16:24], "little") for f in unread if isinstance(f, bytes)]
    # every step before the first one still queued was dropped and counted (none sent before)
    assert missed[0] == first[0] > 0 and len(set(missed)) == 1
    seq = [int.from_bytes(f[8:12], "little") for f in unread if isinstance(f, bytes)]
    assert seq == list(range(QUEUE))


def test_a_frame_held_across_ticks_keeps_its_bytes_and_with_one_buffer_the_frames_are_copied(
    both: Any, one_buffer: Any
) -> None:
    (_, kinds_new), (old, _) = both
    copied, kinds_copied = one_buffer
    # the lazy client read frames that held their tick's buffer while later ticks wrote theirs
    # (the byte-for-byte test above covers them); no tick copied its frames out
    assert kinds_new["late"] > 5 and kinds_new["shared"] > kinds_new["late"] and kinds_new["copied"] == 0
    # with one buffer, the ticks while a frame held it copied their frames out; the same bytes
    assert kinds_copied["copied"] > 5 and kinds_copied["shared"] > 0
    assert kinds_copied["frame"] == kinds_new["frame"]
    assert copied == old


def test_a_client_behind_holds_one_frame_of_a_ticks_buffer_at_most_and_gets_the_same_bytes() -> None:
    loop = asyncio.new_event_loop()
    try:
        sub = Subscriber(limit=QUEUE, loop=loop)
        ticks = [np.arange(t, t + 160, dtype=np.uint8) for t in range(QUEUE + 4)]  # a tick's frames: 2 of 80 B
        for buffer in ticks[:3]:  # behind: the second and third are queued as their own bytes
            sub.offer_frame(Frame(17, buffer.data.toreadonly(), 80, 160))
        taken = [loop.run_until_complete(sub.get()) for _ in range(3)]
        assert [type(f.data) for f in taken if isinstance(f, Frame)] == [memoryview, bytes, bytes]
        sent: list[str | bytes | Close | None] = [sub.render(f) for f in taken if isinstance(f, Frame)]
        for buffer in ticks[3:]:  # QUEUE + 1 more behind none: the oldest (the held one) is dropped
            sub.offer_frame(Frame(17, buffer.data.toreadonly(), 80, 160))
        assert sub.missed == 17 and sub.pending() == QUEUE
        sent += [sub.take() for _ in range(QUEUE)]
    finally:
        loop.close()
    bodies = [bytes(b[80:160]) for b in ticks[:3] + ticks[4:]]
    assert len(sent) == 3 + QUEUE
    # each is its tick's second frame with this client's seq (0, 1, ...) and missed (0, then 17)
    for seq, (frame, body) in enumerate(zip(sent, bodies, strict=True)):
        assert isinstance(frame, bytes) and len(frame) == 80
        assert int.from_bytes(frame[8:12], "little") == seq
        assert int.from_bytes(frame[32:40], "little") == (0 if seq < 3 else 17)
        assert frame[:8] + frame[12:32] + frame[40:] == body[:8] + body[12:32] + body[40:]


def test_a_checkpoint_due_with_a_batch_leaves_the_batch_to_the_frames_call(tmp_path: Any) -> None:
    """A recorded session whose checkpoint and batch fall due on the same tick: the checkpoint is
    taken in Python and the batch still written by the frames call (not by ``_flush``), and so
    are the batches after it (its plan kept: a checkpoint changes nothing the plan holds)."""
    lockstep.warm()
    clock = FakeClock()
    settings = lab_settings(default_session=False, runlib_path=str(tmp_path / "runs.sqlite"), runlib_checkpoint=0.25)
    runs = RunStore(settings)
    manager = SessionManager(settings, clock=clock, runs=runs)
    loop = asyncio.new_event_loop()
    checkpoints = [0]
    checkpoint = Session._checkpoint

    def counted(session: Session, now: float, mirror: bool = False) -> None:
        checkpoints[0] += 1
        checkpoint(session, now, mirror=mirror)

    both_due = frames_read = batches_read = 0
    try:
        sessions = [manager.create(preset="sim-s1-case1", start=True) for _ in range(3)]
        subs = [s.subscribe(loop, False, PAGE)[0] for s in sessions]
        with mock.patch.object(Session, "_checkpoint", counted):
            for tick in range(200):
                before = checkpoints[0]
                clock.now += 1 / 60
                manager.tick_all(jitter=0.001)
                items = []
                for sub in subs:
                    while sub.pending():
                        items.append(loop.run_until_complete(sub.get()))
                if tick < 90:  # (the first batches and those after the log grew at 1 s: plans made, by _flush)
                    continue
                frames_read += sum(isinstance(item, Frame) for item in items)
                batches_read += sum(isinstance(item, Batch) for item in items)
                both_due += checkpoints[0] > before and any(isinstance(item, (Frame, Batch)) for item in items)
    finally:
        loop.close()
        runs.close()
    assert both_due >= 5  # ticks with a checkpoint taken and a batch sent
    assert batches_read == 0 and frames_read > 150
