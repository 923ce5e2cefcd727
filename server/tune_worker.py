"""The automatic tuner as a background job: one spawned process per run, progress over a queue.

``sim_core.autotune.autotune`` is CPU-bound (about 0.4-2 s of compute once the kernel is
compiled), so it runs in a separate process started with the ``spawn`` context: the
server's live loop keeps its thread and its GIL. A reader thread in the server turns the
child's messages into the :class:`TuneJob`'s progress and result.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

_CTX = mp.get_context("spawn")
POLL = 0.05  # s: the reader thread's queue timeout


def _run(preset: str, seed: int, budget: str, compare: bool, overrides: dict[str, Any], out: Any, stop: Any) -> None:
    """The child process: run the tuner, send ``progress`` messages, then ``done`` or ``failed``."""
    try:
        from sim_core.autotune import Progress, TuneCancelledError, autotune

        def progress(p: Progress) -> None:
            out.put(
                (
                    "progress",
                    {"step": p.step, "tries": p.tries, "label": p.label, "fraction": p.fraction, "message": p.message},
                )
            )

        try:
            result = autotune(
                preset,
                seed=seed,
                budget=budget,
                progress=progress,
                cancelled=stop.is_set,
                compare=compare,
                overrides=overrides or None,
            )
        except TuneCancelledError as exc:
            out.put(("cancelled", {"message": str(exc)}))
            return
        report = result.to_json()
        out.put(
            (
                "done",
                {
                    "tuned": report["tuned"],
                    "preset_values": report["preset_values"],
                    "satisfactory": result.satisfactory,
                    "all_steps_met": result.all_met,
                    "completed": result.completed,
                    "steps": [
                        {
                            "number": s["number"],
                            "met": s["met"],
                            "kept": s["kept"],
                            "note": s["note"],
                            "tries": len(s["tries"]),
                        }
                        for s in report["steps"]
                    ],
                    "comparison": report["comparison"],
                    "preset_toml": result.preset_toml(),
                    "report_markdown": result.report_markdown(),
                },
            )
        )
    except Exception as exc:  # reported to the client, not raised in a child nobody watches
        out.put(("failed", {"message": f"{type(exc).__name__}: {exc}"}))


@dataclass
class TuneJob:
    """One tuner run for one session: ``state`` is ``running``, ``done``, ``failed`` or ``cancelled``.

    ``progress``: the last report (``step`` 1-8, ``tries``, ``label``, ``fraction`` 0-1,
    ``message``); ``result``: the tuned values, verdicts and the tuned preset's TOML once
    ``done``; ``started``/``finished``: wall-clock times (s since the epoch).
    """

    preset: str
    seed: int
    budget: str
    compare: bool
    overrides: dict[str, Any] = field(default_factory=dict)
    state: str = "running"
    progress: dict[str, Any] = field(
        default_factory=lambda: {"step": 0, "tries": 0, "label": "", "fraction": 0.0, "message": "starting"}
    )
    updates: int = 0
    result: dict[str, Any] | None = None
    error: str | None = None
    started: float = field(default_factory=time.time)
    finished: float | None = None
    on_finish: Callable[[], None] | None = None  # called once the job has ended (on the reader thread)

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._queue: Any = _CTX.Queue()
        self._stop: Any = _CTX.Event()
        self._proc = _CTX.Process(
            target=_run,
            args=(self.preset, self.seed, self.budget, self.compare, dict(self.overrides), self._queue, self._stop),
            daemon=True,
            name="iwip-tune",
        )

    def start(self) -> TuneJob:
        """Start the child process and the reader thread."""
        self._proc.start()
        threading.Thread(target=self._read, daemon=True, name="iwip-tune-reader").start()
        return self

    @property
    def active(self) -> bool:
        """True while the tuner runs."""
        return self.state == "running"

    def cancel(self) -> None:
        """Ask the tuner to stop before its next try (it answers ``cancelled``)."""
        self._stop.set()

    def _finish(self, state: str, result: dict[str, Any] | None = None, error: str | None = None) -> None:
        with self._lock:
            self.state, self.result, self.error = state, result, error
            self.finished = time.time()
            if state == "done":
                self.progress = {**self.progress, "fraction": 1.0, "message": "done"}
        done, self.on_finish = self.on_finish, None  # drop the reference to the session
        if done is not None:
            done()

    def _read(self) -> None:
        while True:
            try:
                kind, data = self._queue.get(timeout=POLL)
            except queue.Empty:
                if not self._proc.is_alive() and self._queue.empty():
                    code = self._proc.exitcode
                    self._finish("failed", error=f"the tuner's process ended (exit code {code}) without a result")
                    return
                continue
            if kind == "progress":
                with self._lock:
                    self.progress = dict(data)
                    self.updates += 1
                continue
            if kind == "done":
                self._finish("done", result=dict(data))
            elif kind == "cancelled":
                self._finish("cancelled", error=str(data["message"]))
            else:
                self._finish("failed", error=str(data["message"]))
            self._proc.join(timeout=5)
            return

    def to_json(self) -> dict[str, Any]:
        """The job's JSON view (``GET /api/sessions/{id}/tune``)."""
        with self._lock:
            return {
                "state": self.state,
                "preset": self.preset,
                "seed": self.seed,
                "budget": self.budget,
                "compare": self.compare,
                "progress": dict(self.progress),
                "updates": self.updates,
                "result": self.result,
                "error": self.error,
                "started": self.started,
                "finished": self.finished,
            }
