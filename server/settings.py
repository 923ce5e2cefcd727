"""Server settings (pydantic-settings): every field can be set by an ``IWIP_*`` environment variable.

Times are in seconds of wall-clock time unless a name says otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import ByteSize, Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from sim_core.io.package_data import package_folder

WEB_DIR = Path(os.environ.get("IWIP_WEB_DIR") or package_folder("server.api.web_files", "web"))
"""The browser dashboard's folder (``IWIP_WEB_DIR``, else the installed ``web/``)."""


class Settings(BaseSettings):
    """Configuration of the lab server (``IWIP_HOST``, ``IWIP_TOKEN``, ``IWIP_MAX_SESSIONS``...)."""

    model_config = SettingsConfigDict(env_prefix="IWIP_", extra="ignore")

    host: str = Field(default="127.0.0.1", description="bind address; anything but loopback needs a token")
    port: int = Field(default=8000, ge=0, le=65535, description="TCP port (0: any free port)")
    token: str | None = Field(default=None, description="access token (IWIP_TOKEN); None: no check (loopback only)")
    allowed_origins: list[str] = Field(
        default_factory=list, description="extra Origins accepted on WebSocket handshakes"
    )
    allowed_hosts: list[str] = Field(
        default_factory=list, description="extra Host names accepted without a token (besides loopback)"
    )

    max_sessions: int = Field(default=16, ge=1, le=1024, description="most sessions at once")
    max_sessions_per_owner: int = Field(
        default=4,
        ge=1,
        le=1024,
        description="most sessions one browser (its iwip_owner cookie) may have created at once in this process;"
        " one more: 409 naming IWIP_MAX_SESSIONS_PER_OWNER",
    )
    max_imports_per_owner: int = Field(
        default=20,
        ge=0,
        le=10_000,
        description="most imported presets one browser may keep (IWIP_DATA_DIR/imports); one more: 409",
    )
    max_import_bytes_per_owner: ByteSize = Field(
        default=ByteSize(1_000_000),
        ge=1_000,
        description="most bytes of preset text one browser's imported presets may hold together; more: 413, B",
    )
    idle_timeout: float = Field(
        default=900.0, gt=0, description="a session with no client and no request for this long is reaped, s"
    )
    reap_interval: float = Field(default=5.0, gt=0, description="how often idle sessions are looked for, s")
    default_preset: str = Field(
        default="sim-s1-case1", description="preset of the `default` session and of new sessions"
    )
    default_autostart: bool = Field(default=True, description="the `default` session starts running")

    tick_hz: float = Field(default=60.0, ge=30.0, le=1000.0, description="loop rate: pacing ticks per second")
    stream_hz: float = Field(
        default=30.0, ge=30.0, le=1000.0, description="stream rate: batches per second (<= tick_hz)"
    )
    step_budget: float = Field(
        default=0.6,
        gt=0,
        le=1.0,
        description="share of each tick the running sessions may spend stepping, split equally among them"
        " (0.6: a class of 30 keeps real time on one core's share; docs/performance.md 2026-12-24)",
    )
    resync_threshold: float = Field(
        default=0.1, gt=0, description="wall-clock seconds behind the schedule that trigger a re-sync (at any speed)"
    )
    step_chunk_time: float = Field(
        default=0.025,
        gt=0,
        le=1.0,
        description="wall-clock seconds a step request holds a session's lock at a time (stepping and sending)",
    )
    max_run_time: float | None = Field(
        default=None,
        gt=0,
        description="simulated seconds after which a running session pauses (None: never; the window bounds memory)",
    )
    max_run_events: int = Field(
        default=100_000,
        ge=1,
        description="changes (parameter sets, pushes, drag forces) one run keeps in memory; more get 409 until a reset",
    )
    log_window: float = Field(
        default=600.0,
        gt=0,
        description="simulated seconds of log a session keeps in memory; older rows are in the run library, s",
    )
    runlib: bool = Field(default=True, description="record runs in the run library (IWIP_RUNLIB=0: off, no window)")
    runlib_path: str | None = Field(
        default=None, description="the run library's SQLite file (None: IWIP_DATA_DIR/runs.sqlite)"
    )
    runlib_max_bytes: ByteSize = Field(
        default=ByteSize(4 * 2**30),
        ge=1_000_000,
        description="most compressed log bytes the library holds; beyond, the oldest stored runs are deleted, B",
    )
    runlib_checkpoint: float = Field(
        default=2.0, gt=0, le=60.0, description="wall-clock seconds between checkpoints of a running session's run"
    )
    restore_max_time: float = Field(
        default=3600.0,
        ge=0,
        le=86400.0,
        description="simulated seconds of a run a restarted lab process re-simulates to give its session back "
        "(server/runs/restore.py: from the run's last stored state, or t = 0 without one); a run that needs more "
        "is not restored, 0: none is, s",
    )
    runlib_queue_bytes: ByteSize = Field(
        default=ByteSize(256 * 2**20),
        ge=100_000,
        description="most bytes of rows waiting for the library's writer; beyond, checkpoints wait in memory; "
        "while the library's writes fail (disk full, I/O error), the budget of rows held in memory for it: "
        "beyond, a run's newer rows are lost and recorded as such (lost_rows, lost_ranges), B",
    )
    runlib_retry: float = Field(
        default=1.0,
        gt=0,
        le=60.0,
        description="wall-clock seconds between tries of a write the run library's disk refused (full, I/O error)",
    )

    fallen_angle: float = Field(
        default=1.5707963267948966,
        gt=0,
        lt=3.141592653589793,
        description="rad from the upright (|theta1| wrapped to [0, pi]) beyond which the body counts as fallen",
    )
    fallen_hold: float = Field(
        default=0.5,
        ge=0,
        le=60,
        description="simulated seconds the body must stay beyond fallen_angle (or back within it) before "
        "the session says fallen (or recovered)",
    )

    session_log_budget: ByteSize = Field(
        default=ByteSize(2**30),
        ge=10_000,
        description="bytes one session's log may hold (8 B per log column per control step); beyond: requests refused, runs pause",
    )
    server_log_budget: ByteSize = Field(
        default=ByteSize(14 * 2**30),
        ge=10_000,
        description="bytes every session's log together may reserve (each reserves its rows x row bytes at its dt)",
    )
    max_request_substeps: int = Field(
        default=100_000_000,
        ge=1_000,
        description="most RK4 substeps (steps x sim.substeps) one step or compare request may ask for",
    )
    max_body_bytes: ByteSize = Field(
        default=ByteSize(1_048_576),
        ge=1_024,
        description="largest HTTP request body and WebSocket message, B (413, or close 1009, beyond)",
    )
    max_errors: int = Field(default=20, ge=1, le=1_000, description="most validation errors listed in one 422 answer")
    max_jobs: int = Field(
        default=2, ge=1, le=64, description="headless jobs (compares and tuner runs) at once; beyond: 429"
    )
    job_workers: int = Field(default=2, ge=1, le=64, description="worker processes of the compare pool")
    max_read_rows: int = Field(
        default=4_000_000,
        ge=1_000,
        description="most log rows one CSV export gives (rows of a run or a session's time window); beyond: 413",
    )
    shutdown_grace: int = Field(default=1, ge=1, le=30, description="s a stopping server waits for requests in flight")

    client_queue: int = Field(
        default=120, ge=1, le=100_000, description="batches a client may have waiting before the oldest are dropped"
    )
    stalled_client_timeout: float = Field(
        default=10.0,
        gt=0,
        le=3600,
        description="a client whose queue stays full with nothing sent for this long is dropped (close 4408), s",
    )
    history_rows: int = Field(default=120_000, ge=0, description="most rows sent to a client that asks ?history=1")
    history_chunk: int = Field(
        default=400,
        ge=1,
        description="rows per batch when sending history (400 full-rate JSON rows hold the GIL about 6 ms; "
        "2000 held it 42 ms and made the loop re-sync)",
    )
    worker_id: str | None = Field(
        default=None,
        pattern=r"^[a-z][a-z0-9]{0,7}$",
        description="this process's tag in a lab of several processes (w0, w1...): prefixes the session ids it makes (server/workers.py)",
    )
    home_worker: str | None = Field(
        default=None,
        pattern=r"^[a-z][a-z0-9]{0,7}$",
        description="the worker holding `default` and ids without a worker's tag (default: this one)",
    )
    default_session: bool = Field(default=True, description="this process holds the `default` session")
    peers: dict[str, str] = Field(
        default_factory=dict, description="the other workers, tag -> base URL (JSON), for the lists that span them"
    )
    max_connections: int = Field(
        default=1000,
        ge=10,
        le=100_000,
        description="connections and requests in flight at once (uvicorn's limit_concurrency); beyond, new "
        "requests get 503 (a class of 30 pages holds about 100)",
    )
    keep_alive_timeout: int = Field(
        default=5, ge=1, le=300, description="an idle HTTP keep-alive connection is closed after this long, s"
    )
    max_connections_per_client: int = Field(
        default=200,
        ge=1,
        le=100_000,
        description="connections one client address may hold open at once (a page holds 2-4; a classroom behind "
        "one NAT shares an address); beyond, a new connection gets 503 and is closed",
    )
    proxy_addresses: list[str] = Field(
        default_factory=list,
        description="addresses of a front that bounds connections per client itself (nginx, docs/deployment.md): "
        "their connections count toward max_connections only, not max_connections_per_client",
    )
    header_timeout: float = Field(
        default=10.0,
        gt=0,
        le=3600,
        description="a connection's request head must be complete within this long of its opening or of its "
        "previous answer; beyond, 408 (if part of a head came) and the connection closed (an idle keep-alive "
        "connection too, if keep_alive_timeout is longer), s",
    )
    body_timeout: float = Field(
        default=30.0,
        gt=0,
        le=3600,
        description="a request body must be complete within this long of its head; beyond, 408 and the "
        "connection closed, s",
    )
    fd_reserve: int = Field(
        default=256,
        ge=32,
        le=100_000,
        description="file descriptors kept for the process's own files, pools and 3D-view sockets: connections "
        "are capped at RLIMIT_NOFILE minus this (the soft limit is raised towards the hard one first)",
    )
    log_repeat_interval: float = Field(
        default=10.0,
        gt=0,
        le=3600,
        description="a warning or error repeated (same logger, level and message) is logged once per interval; "
        "the repeats left out are counted in one more line, s",
    )
    ws_deflate: bool = Field(default=False, description="per-message deflate on WebSockets (costs CPU per client)")

    @model_validator(mode="after")
    def _consistent(self) -> Settings:
        if self.stream_hz > self.tick_hz:
            raise ValueError(f"stream_hz ({self.stream_hz}) cannot exceed tick_hz ({self.tick_hz})")
        if self.session_log_budget > self.server_log_budget:
            raise ValueError(
                f"session_log_budget ({self.session_log_budget} B) cannot exceed server_log_budget ({self.server_log_budget} B)"
            )
        return self
