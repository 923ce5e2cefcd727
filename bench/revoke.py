"""``./lab bench revoke``: how soon a member's stream closes once its share key is revoked (s)."""

from __future__ import annotations

import json
import statistics
import time

import httpx
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from bench.served import served_lab
from server.auth.privacy import OWNER_COOKIE, new_secret


def _one(base: str, ws_base: str) -> tuple[float, int]:
    """One trial: (s from the revoke request to the member's close, frames after the request)."""
    creator = httpx.Client(base_url=base, headers={"Cookie": f"{OWNER_COOKIE}={new_secret()}"})
    cookie = {"Cookie": f"{OWNER_COOKIE}={new_secret()}"}
    member = httpx.Client(base_url=base, headers=cookie)
    sid = creator.post("/api/sessions", json={"start": True}).json()["id"]
    key = creator.post(f"/api/sessions/{sid}/share").json()["key"]
    member.post(f"/api/sessions/{sid}/join", json={"key": key}).raise_for_status()
    with connect(f"{ws_base}/api/sessions/{sid}/stream", additional_headers=cookie, max_size=None) as ws:
        while json.loads(ws.recv(timeout=10))["type"] != "batch":
            pass
        t0 = time.monotonic()
        creator.delete(f"/api/sessions/{sid}/share").raise_for_status()
        frames = 0
        try:
            while True:
                ws.recv(timeout=30)
                frames += 1
        except ConnectionClosed:
            closed = time.monotonic() - t0
    creator.delete(f"/api/sessions/{sid}")
    return closed, frames


def main(trials: int = 10) -> int:
    """Print the median and max close delay over ``trials`` revocations; returns 0."""
    with served_lab({}) as (_, port):
        results = [_one(f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}") for _ in range(trials)]
    delays = [d for d, _ in results]
    print(f"revocation -> member's stream closed, {trials} trials (target: within 1 s):")
    print(f"  median {statistics.median(delays):.3f} s, max {max(delays):.3f} s")
    print(f"  frames after the revoke request (the closed message included): {[f for _, f in results]}")
    return 0
