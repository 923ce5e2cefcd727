"""Stream clients replaying a session's history (``?history=1``) all at once, from a process of their own: what each got.

Run as ``python -m bench.replays URL COOKIE N`` (used by ``bench/heavy.py`` and the heavy-reads
test): N WebSocket clients of ``URL`` (a stream URL with ``history=1``) each read the hello and
then batches until the history is whole (a batch reaching the hello's ``first_step``), and the
process prints a JSON list, per client, of ``[status, rows, sha256 of the batches]`` (101: the
upgrade answered; a refused upgrade: its HTTP status, 0 and its ``Retry-After``; a stream that
failed: 0, the step it reached and the error). At a lower
priority than the lab (``nice`` +5), as the test's other loads.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import threading
from typing import Any

TIMEOUT = 300.0  # s a client waits for one message
BATCH_HEAD = re.compile(
    r'\{"seq":\d+,"missed":\d+,(?P<body>"type":"batch","first_step":(?P<first>\d+),"steps":(?P<steps>\d+),)'
)
"""The head of a JSON batch (``server/streaming/messages.py``): read without parsing its rows."""


def replay(url: str, cookie: str) -> list[Any]:
    """One client's history of the stream at ``url``: [101, rows, sha256 of the JSON rows or the binary bodies]."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    digest, rows = hashlib.sha256(), 0
    try:
        with connect(url, additional_headers={"cookie": cookie}, max_size=None, open_timeout=TIMEOUT) as ws:
            end = json.loads(ws.recv(timeout=TIMEOUT))["first_step"]  # the hello: the history ends there
            while rows < end:
                frame = ws.recv(timeout=TIMEOUT)
                if isinstance(frame, bytes):
                    from server.streaming.view import decode_frame

                    got = decode_frame(frame)
                    digest.update(b"".join(col.tobytes() for col in got["cols"].values()))
                    first, steps = got["first_step"], got["steps"]
                else:  # a batch's rows as text, not parsed (the status is the client's moment's)
                    head = BATCH_HEAD.match(frame)
                    if head is None:
                        continue
                    digest.update(frame[head.start("body") : frame.rindex(',"events":')].encode())
                    first, steps = int(head["first"]), int(head["steps"])
                rows = first + steps
            return [101, rows, digest.hexdigest()]
    except InvalidStatus as exc:
        return [exc.response.status_code, 0, exc.response.headers.get("retry-after")]
    except Exception as exc:  # (dropped, timed out: said, not lost in a thread)
        return [0, rows, repr(exc)]


def replay_all(url: str, cookie: str, n: int) -> list[list[Any]]:
    """``n`` clients' :func:`replay` at once, one thread each."""
    out: list[list[Any]] = [[] for _ in range(n)]

    def one(i: int) -> None:
        out[i] = replay(url, cookie)

    threads = [threading.Thread(target=one, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


if __name__ == "__main__":
    os.nice(5)
    print(json.dumps(replay_all(sys.argv[1], sys.argv[2], int(sys.argv[3]))))
