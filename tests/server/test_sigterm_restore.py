"""A graceful stop (SIGTERM, as Ctrl-C) keeps the class's work: the restarted lab gives back
every private session with its id, owner, share key and state, and not one row lost
(server/sessions/shutdown.py, server/runs/restore.py). The real ``iwip-lab serve`` in a subprocess."""

from __future__ import annotations

import csv
import io
import signal
import time
from pathlib import Path

import httpx
import pytest

from bench.served import free_port
from server.auth.privacy import OWNER_COOKIE, new_secret
from server.runs.restore import HANDED_OVER_NOTE
from tests.browser.lab_process import served

pytestmark = pytest.mark.integration  # the real iwip-lab serve in a subprocess

CHECKPOINTS = {"IWIP_RUNLIB_CHECKPOINT": "5"}  # s: the running session's last second only the stop writes


def _rows(http: httpx.Client, sid: str) -> list[list[str]]:
    answer = http.get(f"/api/sessions/{sid}/export.csv")
    assert answer.status_code == 200, answer.text
    return list(csv.reader(io.StringIO(answer.text)))


@pytest.mark.timeout(240)
@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "Ctrl-C"])
def test_sigterm_and_restart_keep_private_sessions_reachable_by_their_owner_with_no_row_lost(
    tmp_path: Path, stop: signal.Signals
) -> None:
    """A paused private session (its rows compared with the CSV before the stop) and a running
    one, whose rows after its last checkpoint (5 s apart) only the stop's hand-over writes."""
    port, alice, bob, carol = free_port(), new_secret(), new_secret(), new_secret()
    base = f"http://127.0.0.1:{port}"
    with (
        httpx.Client(base_url=base, cookies={OWNER_COOKIE: alice}, timeout=60) as owner,
        httpx.Client(base_url=base, cookies={OWNER_COOKIE: bob}, timeout=60) as member,
        httpx.Client(base_url=base, cookies={OWNER_COOKIE: carol}, timeout=60) as stranger,
    ):
        with served(port, tmp_path, alice, env=CHECKPOINTS) as (proc, _http):
            paused = owner.post("/api/sessions", json={"start": False}).json()["id"]
            alpha1 = owner.get(f"/api/sessions/{paused}").json()["config"]["controller.astw.alpha1"]
            owner.patch(f"/api/sessions/{paused}/params", json={"controller.astw.alpha1": 1.5 * alpha1})
            assert (
                owner.post(f"/api/sessions/{paused}/control", json={"action": "step", "steps": 2345}).status_code == 200
            )
            link = owner.post(f"/api/sessions/{paused}/share").json()
            assert member.post(f"/api/sessions/{paused}/join", json={"key": link["key"]}).status_code == 200
            running = owner.post("/api/sessions", json={"start": True}).json()["id"]
            while owner.get(f"/api/sessions/{running}").json()["t"] < 1.0:  # no checkpoint yet (5 s)
                time.sleep(0.05)
            before = _rows(owner, paused)
            proc.send_signal(stop)
            proc.wait(timeout=60)
        with served(port, tmp_path, alice, env=CHECKPOINTS):
            info = owner.get(f"/api/sessions/{paused}").json()
            assert info["state"] == "paused" and info["t"] == pytest.approx(2345 * info["dt"])
            assert info["reason"] == HANDED_OVER_NOTE.format(t=info["t"])
            assert owner.get(f"/api/sessions/{paused}").json()["config"]["controller.astw.alpha1"] == 1.5 * alpha1
            assert _rows(owner, paused) == before  # every row, byte for byte as text
            assert member.get(f"/api/sessions/{paused}").status_code == 200  # joined by the key: a member again
            assert stranger.get(f"/api/sessions/{paused}").status_code == 404  # still private
            assert stranger.post(f"/api/sessions/{paused}/join", json={"key": link["key"]}).status_code == 200
            back = owner.get(f"/api/sessions/{running}").json()
            assert back["state"] == "paused" and back["t"] > 1.0  # up to the stop, not the last checkpoint
            assert back["reason"] == HANDED_OVER_NOTE.format(t=back["t"])
            rows = _rows(owner, running)
            assert len(rows) - 1 == round(back["t"] / back["dt"])  # one row per step from t = 0
