"""The nginx deployment (deploy/nginx/iwip-lab.conf, README): Debian's nginx in front of two lab
processes on loopback, sessions on both driven through it, the 3D view's WebSocket included.

The configuration file of the repository is used as written; only its addresses are
replaced by free loopback ports. Each lab process is started as the README says (worker
tag, home worker, peers, one token).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from iwip_lab.served import free_port
from server.workers import tag_of

from .drive import drive, wait_health

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "deploy" / "nginx" / "iwip-lab.conf"
TOKEN = "a-token-through-nginx"


def nginx_binary() -> str:
    """Debian's nginx (``./lab test`` installs it when missing)."""
    found = shutil.which("nginx") or ("/usr/sbin/nginx" if os.access("/usr/sbin/nginx", os.X_OK) else None)
    assert found, "nginx is not installed: ./lab test installs Debian's nginx (apt-get install nginx)"
    return found


def render(conf: str, front: int, w0: int, w1: int) -> str:
    """The repository's configuration with its example addresses replaced."""
    conf = conf.replace("127.0.0.1:8101", f"127.0.0.1:{w0}").replace("127.0.0.1:8102", f"127.0.0.1:{w1}")
    out, n = re.subn(r"listen 8000;", f"listen 127.0.0.1:{front};", conf)
    assert n == 1
    return out


@pytest.mark.timeout(180)
def test_nginx_routes_two_lab_processes_by_session_id(tmp_path: Path) -> None:
    nginx = nginx_binary()
    front, p0, p1 = free_port(), free_port(), free_port()
    (tmp_path / "logs").mkdir()
    (tmp_path / "iwip-lab.conf").write_text(render(CONF.read_text(), front, p0, p1))
    temp = tmp_path / "temp"
    temp.mkdir()
    main = f"""
pid {tmp_path}/nginx.pid;
error_log {tmp_path}/logs/error.log warn;
daemon off;
events {{ worker_connections 256; }}
http {{
    access_log off;
    client_body_temp_path {temp}/body;
    proxy_temp_path {temp}/proxy;
    fastcgi_temp_path {temp}/fastcgi;
    uwsgi_temp_path {temp}/uwsgi;
    scgi_temp_path {temp}/scgi;
    include {tmp_path}/iwip-lab.conf;
}}
"""
    (tmp_path / "nginx.conf").write_text(main)
    base_env = {k: v for k, v in os.environ.items() if not k.startswith("IWIP_")}
    base_env["IWIP_DATA_DIR"] = os.environ.get("IWIP_DATA_DIR", "")
    labs = []
    for tag, port, peer_tag, peer_port in (("w0", p0, "w1", p1), ("w1", p1, "w0", p0)):
        env = {
            **base_env,
            "IWIP_WORKER_ID": tag,
            "IWIP_HOME_WORKER": "w0",
            "IWIP_DEFAULT_SESSION": "true" if tag == "w0" else "false",
            "IWIP_PEERS": json.dumps({peer_tag: f"http://127.0.0.1:{peer_port}"}),
            "IWIP_TOKEN": TOKEN,
        }
        cmd = [sys.executable, "-m", "iwip_lab.cli", "serve", "--workers", "1", "--port", str(port)]
        labs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
    proxy = None
    args = [nginx, "-p", str(tmp_path), "-e", str(tmp_path / "logs" / "error.log"), "-c", str(tmp_path / "nginx.conf")]
    try:
        checked = subprocess.run([*args, "-t"], capture_output=True, text=True)
        assert checked.returncode == 0, checked.stderr
        proxy = subprocess.Popen(args, stderr=subprocess.PIPE)
        for port in (p0, p1):
            wait_health(f"http://127.0.0.1:{port}", token=TOKEN)
        wait_health(f"http://127.0.0.1:{front}", token=TOKEN)
        found = drive(f"127.0.0.1:{front}", token=TOKEN)
        assert {tag_of(sid) for sid in found["made"]} == {"w0", "w1"}
        assert found["refused_3d"] and all(n > 0 for n in found["views"].values())
    finally:
        for p in [proxy, *labs]:
            if p is not None and p.poll() is None:
                p.terminate()
        for p in [proxy, *labs]:
            if p is not None:
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
