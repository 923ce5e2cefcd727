"""A lab served in a subprocess on a free loopback port, for the benchmarks (started, waited for, stopped)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@contextmanager
def served_lab(env: dict[str, str], start_timeout: float = 60.0) -> Iterator[tuple[subprocess.Popen[bytes], int]]:
    """``iwip-lab serve``, one lab process, on loopback with ``env`` over this process's
    environment (no token); yields (process, port) once ``/api/health`` answers (within
    ``start_timeout`` s); terminated (then killed) on exit."""
    port = free_port()
    full_env = {**os.environ, **env}
    full_env.pop("IWIP_TOKEN", None)
    cmd = [sys.executable, "-m", "iwip_lab.cli.main", "serve", "--host", "127.0.0.1", "--port", str(port)]
    proc = subprocess.Popen(cmd, env=full_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + start_timeout
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=10) as resp:
                    resp.read()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    err = proc.stderr.read().decode() if proc.stderr else ""
                    raise RuntimeError(f"the server did not start: {err}") from None
                time.sleep(0.2)
        yield proc, port
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
