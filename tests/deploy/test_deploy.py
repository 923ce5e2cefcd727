"""Several lab processes as one lab: two lab processes behind Debian's nginx with the shipped
configuration (deploy/nginx/iwip-lab.conf, docs/deployment.md).

The two processes get the environment the systemd template unit gives its instances (worker
tag, home worker, peers, one token: tests/deploy/labs.py). Through nginx: sessions made on
both workers (their ids say which), each reached by its id for the API, the binary stream and
the 3D view (viser's WebSocket), ``default`` shared, private sessions invisible to another
browser, one list spanning both workers, a compare of a session on the second worker shown
as ghosts there, the token required. (A restart of one process: tests/deploy/test_restart.py;
the page itself through nginx in Chromium: tests/browser/test_two_workers.py.)
"""

from __future__ import annotations

from pathlib import Path

import pytest

from server.ids import route, tag_of

from .drive import drive
from .labs import TOKEN, deployed


def test_route_follows_the_id_tag_else_the_home_worker() -> None:
    tags = {"w0", "w1", "w2"}
    assert route("w2-abcdef", tags, "w0") == "w2"
    assert route("default", tags, "w0") == "w0"
    assert route("w7-abcdef", tags, "w0") == "w0"  # a tag no worker has: the home
    assert route("mine", tags, "w0") == "w0" and tag_of("W1-x") is None and tag_of("w1x") is None


@pytest.mark.timeout(300)
def test_nginx_routes_two_lab_processes_by_session_id(tmp_path: Path) -> None:
    with deployed(tmp_path) as lab:
        found = drive(lab.host, token=TOKEN, compare=True)
    made = found["made"]
    assert isinstance(made, list) and {tag_of(sid) for sid in made} == {"w0", "w1"}  # both hold sessions
    views = found["views"]
    assert isinstance(views, dict) and all(n > 0 for n in views.values())  # the 3D view of each answered
    assert found["refused_3d"]  # and not to another browser
