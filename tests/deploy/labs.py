"""Two lab processes behind Debian's nginx with the shipped configuration, as docs/deployment.md deploys them.

Each lab process is the ordinary ``iwip-lab serve`` with the environment the systemd template
unit (``deploy/systemd/iwip-lab@.service``) gives an instance: its tag, the home worker, its
peers and the one token. nginx runs as a plain process with ``deploy/nginx/iwip-lab.conf`` as
written, only its example addresses replaced by free loopback ports. :meth:`Deployment.restart`
starts a process again with the same environment, as systemd's ``Restart=on-failure`` does.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from bench.served import free_port
from server.ids import tag_of

from .drive import wait_health

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "deploy" / "nginx" / "iwip-lab.conf"
TOKEN = "a-token-for-the-whole-lab"
EXAMPLE_PORTS = {"w0": 8101, "w1": 8102}  # the configuration's example upstreams
RESTARTING = {"detail": "the lab process of this request is restarting; retry shortly"}
"""nginx's answer (503, ``Retry-After: 1``) for a request whose lab process is down."""


def nginx_binary() -> str:
    """Debian's nginx (``./lab test`` installs it when missing)."""
    found = shutil.which("nginx") or ("/usr/sbin/nginx" if os.access("/usr/sbin/nginx", os.X_OK) else None)
    assert found, "nginx is not installed: ./lab test installs Debian's nginx (apt-get install nginx)"
    return found


def render(conf: str, front: int, ports: Mapping[str, int]) -> str:
    """The repository's configuration with its example addresses replaced by ``ports`` (tag -> port)
    and its listening port by ``front`` on loopback."""
    for tag, example in EXAMPLE_PORTS.items():
        conf = conf.replace(f"127.0.0.1:{example};", f"127.0.0.1:{ports[tag]};")
        conf = conf.replace(f"127.0.0.1:{example} ", f"127.0.0.1:{ports[tag]} ")
    out, n = re.subn(r"listen 8000;", f"listen 127.0.0.1:{front};", conf)
    assert n == 1
    return out


def lab_env(tag: str, ports: Mapping[str, int], token: str | None, base: Mapping[str, str]) -> dict[str, str]:
    """The environment of lab process ``tag`` (``w0`` is the home worker) over ``base``."""
    env = {k: v for k, v in base.items() if k != "IWIP_TOKEN"}
    env.update(
        IWIP_WORKER_ID=tag,
        IWIP_HOME_WORKER="w0",
        IWIP_DEFAULT_SESSION="true" if tag == "w0" else "false",
        IWIP_PEERS=json.dumps({t: f"http://127.0.0.1:{p}" for t, p in ports.items() if t != tag}),
        IWIP_PROXY_ADDRESSES='["127.0.0.1"]',
    )
    if token:
        env["IWIP_TOKEN"] = token
    return env


@dataclass
class LabProcess:
    """One lab process: its tag, port, environment and (once started) process."""

    tag: str
    port: int
    env: dict[str, str]
    proc: subprocess.Popen[str] | None = None
    lines: list[str] = field(default_factory=list)

    def start(self) -> None:
        """Start ``iwip-lab serve`` on 127.0.0.1:port in a process group of its own; its stderr kept in ``lines``."""
        cmd = [sys.executable, "-m", "iwip_lab.cli.main", "serve", "--host", "127.0.0.1", "--port", str(self.port)]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, process_group=0
        )
        stderr = self.proc.stderr
        assert stderr is not None
        threading.Thread(target=lambda: self.lines.extend(iter(stderr.readline, "")), daemon=True).start()

    def wait_up(self, timeout: float, token: str | None) -> None:
        """Wait until the process answers ``/api/health`` (within ``timeout`` s); fails at once if it exits."""
        end = time.monotonic() + timeout
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        while True:
            assert self.proc is not None and self.proc.poll() is None, f"{self.tag} exited: {self.lines[-5:]}"
            try:
                if httpx.get(f"http://127.0.0.1:{self.port}/api/health", headers=headers, timeout=5).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            assert time.monotonic() < end, f"{self.tag} did not answer within {timeout:g} s: {self.lines[-5:]}"
            time.sleep(0.1)

    def kill(self) -> None:
        """SIGKILL the process and what is left of its group (its compare pool), and reap it."""
        assert self.proc is not None
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)

    def stop(self) -> None:
        """SIGTERM (as ``systemctl stop``), SIGKILL after 30 s."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.kill()


@dataclass
class Deployment:
    """Lab processes by tag behind nginx listening on 127.0.0.1:``front``."""

    labs: dict[str, LabProcess]
    front: int
    token: str | None

    @property
    def host(self) -> str:
        """nginx's address, ``127.0.0.1:PORT``."""
        return f"127.0.0.1:{self.front}"

    def restart(self, tag: str) -> None:
        """Start lab process ``tag`` again with the same environment and port (as systemd would)."""
        self.labs[tag].start()


@contextlib.contextmanager
def nginx(
    tmp_path: Path, front: int, ports: Mapping[str, int], conf: str | None = None
) -> Iterator[subprocess.Popen[bytes]]:
    """Debian's nginx on 127.0.0.1:``front`` with the shipped configuration (or ``conf``, its text
    with some values changed) in front of ``ports``."""
    binary = nginx_binary()
    (tmp_path / "iwip-lab.conf").write_text(render(CONF.read_text() if conf is None else conf, front, ports))
    (tmp_path / "logs").mkdir(exist_ok=True)
    temp = tmp_path / "temp"
    temp.mkdir(exist_ok=True)
    paths = "\n".join(
        f"    {kind}_temp_path {temp}/{kind};" for kind in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi")
    )
    # root's workers would run as nobody, unable to write a body beyond 16 KiB under pytest's 0700
    # folder (a 500): they run as the harness, as Debian's www-data writes /var/lib/nginx
    user = "user root;\n" if os.geteuid() == 0 else ""
    (tmp_path / "nginx.conf").write_text(
        f"{user}pid {tmp_path}/nginx.pid;\ndaemon off;\nevents {{ worker_connections 1024; }}\n"
        f"http {{\n    access_log off;\n{paths}\n    include {tmp_path}/iwip-lab.conf;\n}}\n"
    )
    args = [binary, "-p", str(tmp_path), "-e", str(tmp_path / "logs" / "error.log"), "-c", str(tmp_path / "nginx.conf")]
    checked = subprocess.run([*args, "-t"], capture_output=True, text=True)
    assert checked.returncode == 0, checked.stderr
    proxy = subprocess.Popen(args, stderr=subprocess.DEVNULL)
    try:
        yield proxy
    finally:
        proxy.terminate()
        try:
            proxy.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proxy.kill()
            proxy.wait()


@contextlib.contextmanager
def deployed(
    tmp_path: Path, token: str | None = TOKEN, env: Mapping[str, str] | None = None, start: float = 180.0
) -> Iterator[Deployment]:
    """Lab processes w0 and w1 (one run library in ``tmp_path``/data, ``env`` over the test's
    environment) behind nginx, once both answer through it (within ``start`` s); stopped on exit."""
    ports = {tag: free_port() for tag in EXAMPLE_PORTS}
    base = {**os.environ, "IWIP_DATA_DIR": str(tmp_path / "data"), **(env or {})}
    labs = {tag: LabProcess(tag, port, lab_env(tag, ports, token, base)) for tag, port in ports.items()}
    front = free_port()
    try:
        for lab in labs.values():
            lab.start()
        deadline = time.monotonic() + start
        for lab in labs.values():
            lab.wait_up(max(1.0, deadline - time.monotonic()), token)
        with nginx(tmp_path, front, ports):
            wait_health(f"http://127.0.0.1:{front}", timeout=30, token=token)
            yield Deployment(labs, front, token)
    finally:
        for lab in labs.values():
            lab.stop()


def session_on(http: httpx.Client, tag: str, timeout: float = 30.0) -> str:
    """A new paused session that nginx placed on worker ``tag`` (new sessions go to the workers in
    turn; one that was down is tried again 2 s later); the others made on the way are deleted."""
    end = time.monotonic() + timeout
    while True:
        sid = http.post("/api/sessions", json={"start": False}).json()["id"]
        if tag_of(sid) == tag:
            return sid
        assert http.delete(f"/api/sessions/{sid}").status_code == 204
        assert time.monotonic() < end, f"no new session landed on {tag} within {timeout:g} s"
        time.sleep(0.2)
