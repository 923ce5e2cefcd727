"""Helpers of the server tests: settings, headless twins, exact comparison, a real uvicorn on loopback."""

from __future__ import annotations

import itertools
import json
import os
import tempfile
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import uvicorn
from fastapi.testclient import TestClient
from websockets.sync.client import connect

from server.app import create_app
from server.jobs.pool import JobPool
from server.main import bind, uvicorn_config
from server.runs.recorder import RunStore
from server.sessions.manager import SessionManager
from server.settings import Settings
from sim_core import Simulation
from sim_core.config.presets import load_preset
from sim_core.config.readings import DEFAULT_READING, reading_overrides
from sim_core.engine import layout as Lo

PRESET = "sim-s1-case1"


def lab_settings(**overrides: Any) -> Settings:
    """Settings for tests: default session paused, TestClient's host allowed."""
    values: dict[str, Any] = {"default_autostart": False, "allowed_hosts": ["testserver"], "default_preset": PRESET}
    # each lab its own run library unless told: a stopped lab leaves its runs recording, and the
    # next lab on the same library gives their sessions back (server/runs/restore.py)
    data_dir = os.environ.get("IWIP_DATA_DIR")  # (a test's own, maybe not made yet)
    if data_dir:
        os.makedirs(data_dir, exist_ok=True)
    values["runlib_path"] = os.path.join(tempfile.mkdtemp(dir=data_dir), "runs.sqlite")
    values.update(overrides)
    return Settings(**values)


def isolated_settings(**overrides: Any) -> Settings:
    """:func:`lab_settings` read with no ``IWIP_*`` variable of the machine (for a fixture wider than one test)."""
    with pytest.MonkeyPatch.context() as env:
        for name in Settings.model_fields:
            env.delenv(f"IWIP_{name.upper()}", raising=False)
        return lab_settings(**overrides)


def manager_of(client: TestClient) -> SessionManager:
    """The app's session manager (to read a session's exact log)."""
    manager: SessionManager = client.app.state.manager  # type: ignore[attr-defined]
    return manager


def jobs_of(client: TestClient) -> JobPool:
    """The app's job pool (its slots: compare, tuner, heavy reads)."""
    jobs: JobPool = client.app.state.jobs  # type: ignore[attr-defined]
    return jobs


def runs_of(client: TestClient) -> RunStore:
    """The app's run library (the lab of a test that gave it a ``runlib_path``)."""
    runs = manager_of(client).runs
    assert runs is not None, "the lab has no run library"
    return runs


def headless(preset: str = PRESET, reading: str = DEFAULT_READING, **overrides: Any) -> Simulation:
    """A fresh headless simulation of ``preset`` under ``reading`` (the live session's independent twin)."""
    cfg = {**load_preset(preset).overrides, **reading_overrides(reading, preset)}
    cfg.update(overrides)
    return Simulation(cfg, preset=preset, reading=reading)


def same(a: np.ndarray, b: np.ndarray) -> bool:
    """Exactly equal arrays (NaN equal to NaN)."""
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))


def rows_of(batches: list[dict[str, Any]]) -> np.ndarray:
    """The rows of stream batches as one float array (null -> NaN)."""
    rows = [r for b in batches for r in b["rows"]]
    return np.array(rows, dtype=float).reshape(len(rows), len(Lo.COLUMNS))


def wait_for(predicate: Callable[[], bool], timeout: float = 20.0, interval: float = 0.01) -> bool:
    """Poll ``predicate`` until true or ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


class LiveServer:
    """The app under a real uvicorn on 127.0.0.1, a free port, in a thread (``iwip-lab serve``'s configuration)."""

    def __init__(self, settings: Settings) -> None:
        self.app = create_app(settings)
        self.sock = bind("127.0.0.1", 0)
        self.port = self.sock.getsockname()[1]
        self.server = uvicorn.Server(uvicorn_config(self.app, settings))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)

    @property
    def http(self) -> str:
        """Base URL for HTTP."""
        return f"http://127.0.0.1:{self.port}"

    @property
    def ws(self) -> str:
        """Base URL for WebSockets."""
        return f"ws://127.0.0.1:{self.port}"

    @property
    def manager(self) -> SessionManager:
        """The app's session manager."""
        manager: SessionManager = self.app.state.manager
        return manager

    def start(self) -> LiveServer:
        """Start serving; returns once uvicorn listens."""
        self.thread.start()
        if not wait_for(lambda: self.server.started, timeout=20):
            raise RuntimeError("uvicorn did not start")
        return self

    def stop(self) -> None:
        """Stop serving."""
        self.server.should_exit = True
        self.thread.join(timeout=10)
        self.sock.close()


class StreamWatch:
    """A client of one session's JSON stream in a thread: the wall time (monotonic s) of every
    batch and the session's re-sync count it reported."""

    def __init__(self, url: str) -> None:
        self.arrivals: list[float] = []
        self.resyncs: list[int] = []
        self._stop = threading.Event()
        self._ws = connect(url, max_size=None, compression=None)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = json.loads(self._ws.recv(timeout=0.5))
            except TimeoutError:
                continue
            except Exception:
                return
            if msg["type"] == "batch":
                self.resyncs.append(int(msg["status"]["resyncs"]))
                self.arrivals.append(time.monotonic())

    def assert_streamed_during(self, t0: float, t1: float, work: str) -> None:
        """Batches came all along [t0, t1] (wall s): some in each half of it. A loop that waited
        on the work would send none until it ended. (How long the gaps are, on this machine:
        ``./lab bench loop``.)"""
        mid = 0.5 * (t0 + t1)
        first = [t for t in self.arrivals if t0 < t < mid]
        second = [t for t in self.arrivals if mid <= t < t1]
        assert first and second and len(first) + len(second) >= 3, (
            f"the default stream got {len(first)} + {len(second)} batches during {t1 - t0:.1f} s of {work}"
        )

    def largest_gap(self, t0: float, t1: float) -> float:
        """The longest wait between two batches that touches [t0, t1] (wall s)."""
        times = list(self.arrivals)
        inside = [i for i, at in enumerate(times) if t0 <= at <= t1]
        lo = max(0, (inside[0] if inside else 0) - 1)
        hi = min(len(times), (inside[-1] if inside else len(times) - 1) + 2)
        return max((b - a for a, b in itertools.pairwise(times[lo:hi])), default=t1 - t0)

    def resyncs_between(self, t0: float, t1: float) -> int:
        """Re-syncs the session reported from the last batch before ``t0`` to the first after ``t1``."""
        pairs = list(zip(self.arrivals, self.resyncs, strict=False))
        before = [r for at, r in pairs if at < t0]
        after = [r for at, r in pairs if at > t1]
        return after[0] - before[-1]

    def close(self) -> None:
        """Stop reading and close the connection."""
        self._stop.set()
        self._thread.join(timeout=5)
        self._ws.close()


# docs/api.md, "Binary frames": the status block's fields, written out (no server code)
DOC_STATUS_FIELDS = (
    "t step speed rtf lag jitter resyncs saturated diverged_t fallen fallen_t clients metrics.samples metrics.t0 "
    "metrics.t1 metrics.ise metrics.iae metrics.settling_time metrics.peak_tau metrics.control_energy "
    "metrics.chattering metrics.chattering_cmd metrics.final_wheel_speed metrics.final_theta1 metrics.peak_k1 "
    "metrics.saturated_time metrics.max_abs_theta1"
).split()


def reference_status(frame: bytes) -> dict[str, Any] | None:
    """The Status of a binary batch frame read as docs/api.md says (None: no status block)."""
    import math
    import struct

    assert frame[:4] == b"IWB2"
    (header_bytes,) = struct.unpack_from("<H", frame, 4)
    (n_status,) = struct.unpack_from("<H", frame, 46)
    if n_status == 0:
        return None
    assert n_status == len(DOC_STATUS_FIELDS)
    (meta_bytes,) = struct.unpack_from("<I", frame, 48)
    block = struct.unpack_from(f"<{n_status}d", frame, header_bytes - 8 * n_status)
    meta = json.loads(frame[len(frame) - meta_bytes :])
    status: dict[str, Any] = {"state": meta["state"], "reason": meta["reason"]}
    metrics: dict[str, Any] = {}
    for name, v in zip(DOC_STATUS_FIELDS, block, strict=True):
        value: Any = v if math.isfinite(v) else None
        if value is not None and name in ("saturated", "fallen"):
            value = {0.0: False, 1.0: True}[value]
        elif value is not None and name in ("step", "resyncs", "clients", "metrics.samples"):
            assert value == int(value)
            value = int(value)
        if name.startswith("metrics."):
            metrics[name[8:]] = value
        else:
            status[name] = value
    status["metrics"] = metrics if metrics["samples"] else {"samples": 0}
    return status


def status_snapshot(
    state: str = "paused", reason: str | None = None, rows: np.ndarray | None = None, **numbers: float
) -> Any:
    """A StatusSnapshot for encoding tests: ``numbers`` by name (the rest 0), the metrics of ``rows``."""
    from server.sessions.live_metrics import RunningMetrics
    from server.streaming.status import StatusSnapshot
    from server.streaming.view import STATUS_NUMBERS

    metrics = RunningMetrics(1e-3)
    if rows is not None:
        metrics.update(np.ascontiguousarray(rows))
    values = [float(numbers.pop(name, 0.0)) for name in STATUS_NUMBERS]
    assert not numbers, f"not status numbers: {sorted(numbers)}"
    return StatusSnapshot.of(values, metrics.state, dt=metrics.dt, dwell_n=metrics.dwell_n, state=state, reason=reason)


class Clock:
    """A settable clock (s) for the 3D ghosts (the ``clock`` fixture of conftest.py installs it)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now
