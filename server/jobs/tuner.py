"""The automatic tuner as a background job: one child process per run, progress as JSON lines.

``sim_core.tuning.autotune.autotune`` is CPU-bound (about 0.4-2 s of compute once the kernel is
compiled), so it runs in a separate Python process (``python -m server.jobs.tuner``, a
fresh interpreter: nothing of the server's is inherited or re-imported): the server's live
loop keeps its thread and its GIL. The child reads its arguments as one JSON line on
stdin, writes one JSON line per message on stdout (``progress``, then ``done``,
``cancelled`` or ``failed``) and stops before its next try when it reads ``cancel`` on
stdin. A reader thread in the server turns those lines into the :class:`TuneJob`'s
progress and result.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parents[2]


def _send(kind: str, data: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps([kind, data]) + "\n")
    sys.stdout.flush()


def child() -> int:
    """The child process: run the tuner on the arguments read from stdin, report on stdout."""
    args = json.loads(sys.stdin.readline())
    stop = threading.Event()

    def watch() -> None:
        for line in sys.stdin:
            if line.strip() == "cancel":
                stop.set()
                return
        stop.set()  # the server went away: stop too

    threading.Thread(target=watch, daemon=True).start()
    try:
        from sim_core.tuning.autotune import Progress, TuneCancelledError, autotune

        def progress(p: Progress) -> None:
            _send(
                "progress",
                {"step": p.step, "tries": p.tries, "label": p.label, "fraction": p.fraction, "message": p.message},
            )

        try:
            result = autotune(
                args["preset"],
                seed=int(args["seed"]),
                budget=str(args["budget"]),
                progress=progress,
                cancelled=stop.is_set,
                compare=bool(args["compare"]),
                overrides=args.get("overrides") or None,
                reading=args.get("reading"),
            )
        except TuneCancelledError as exc:
            _send("cancelled", {"message": str(exc)})
            return 0
        report = result.to_json()
        steps = [
            {"number": s["number"], "met": s["met"], "kept": s["kept"], "note": s["note"], "tries": len(s["tries"])}
            | {k: s[k] for k in ("applies", "skipped") if k in s}  # a step that does not apply on the system
            for s in report["steps"]
        ]
        _send(
            "done",
            {
                "tuned": report["tuned"],
                "preset_values": report["preset_values"],
                "satisfactory": result.satisfactory,
                "all_steps_met": result.all_met,
                "completed": result.completed,
                "steps": steps,
                "comparison": report["comparison"],
                "preset_toml": result.preset_toml(),
                "report_markdown": result.report_markdown(),
            },
        )
    except Exception as exc:  # reported to the client, not raised in a child nobody watches
        _send("failed", {"message": f"{type(exc).__name__}: {exc}"})
    return 0


@dataclass
class TuneJob:
    """One tuner run for one session: ``state`` is ``running``, ``done``, ``failed`` or ``cancelled``.

    ``progress``: the last report (``step`` 1-8, ``tries``, ``label``, ``fraction`` 0-1,
    ``message``); ``updates``: reports so far; ``result``: the tuned values, verdicts and
    the tuned preset's TOML once ``done``; ``started``/``finished``: wall-clock times (s
    since the epoch).
    """

    preset: str
    seed: int
    budget: str
    compare: bool
    overrides: dict[str, Any] = field(default_factory=dict)
    reading: str | None = None  # the scenario's reading (None: the default reading)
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
        self._proc: subprocess.Popen[str] | None = None
        self._stderr: IO[str] = tempfile.TemporaryFile(mode="w+", encoding="utf-8")  # closed by _read

    def start(self) -> TuneJob:
        """Start the child process and the reader thread."""
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "server.jobs.tuner"],
            cwd=ROOT,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
        )
        args = {
            "preset": self.preset,
            "seed": self.seed,
            "budget": self.budget,
            "compare": self.compare,
            "overrides": self.overrides,
            "reading": self.reading,
        }
        self._write(json.dumps(args))
        threading.Thread(target=self._read, daemon=True, name="iwip-tune-reader").start()
        return self

    def _write(self, line: str) -> None:
        stdin: IO[str] | None = self._proc.stdin if self._proc is not None else None
        if stdin is None:
            return
        try:
            stdin.write(line + "\n")
            stdin.flush()
        except (BrokenPipeError, ValueError, OSError):
            pass  # the child has ended already

    @property
    def active(self) -> bool:
        """True while the tuner runs."""
        return self.state == "running"

    def cancel(self) -> None:
        """Ask the tuner to stop before its next try (it answers ``cancelled``)."""
        if self.active:
            self._write("cancel")

    def terminate(self) -> None:
        """End the child process now (the server is stopping); the job ends ``failed``."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.terminate()

    def _finish(self, state: str, result: dict[str, Any] | None = None, error: str | None = None) -> None:
        with self._lock:
            if self.state != "running":
                return
            self.state, self.result, self.error = state, result, error
            self.finished = time.time()
            if state == "done":
                self.progress = {**self.progress, "fraction": 1.0, "message": "done"}
        done, self.on_finish = self.on_finish, None  # drop the reference to the session
        if done is not None:
            done()

    def _read(self) -> None:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        for line in proc.stdout:
            try:
                kind, data = json.loads(line)
            except ValueError:
                continue  # not one of ours (a library printing)
            if kind == "progress":
                with self._lock:
                    self.progress = dict(data)
                    self.updates += 1
            elif kind == "done":
                self._finish("done", result=dict(data))
            elif kind == "cancelled":
                self._finish("cancelled", error=str(data["message"]))
            else:
                self._finish("failed", error=str(data["message"]))
        code = proc.wait()
        self._stderr.seek(0)
        err = self._stderr.read()[-2000:]
        self._stderr.close()
        self._finish("failed", error=f"the tuner's process ended (exit code {code}) without a result: {err}")
        for pipe in (proc.stdin, proc.stdout):
            if pipe is not None:
                pipe.close()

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


if __name__ == "__main__":
    sys.exit(child())
