"""Session ids and the worker tag they carry: which lab process holds a session.

In a lab of several processes behind nginx (``deploy/nginx/iwip-lab.conf``, docs/deployment.md),
each process has a tag (``IWIP_WORKER_ID``: ``w0``, ``w1``...) and every session id it makes is
``<tag>-<128 random bits>``, so the id alone says where the session lives: nginx's ``map``
routes ``/api/sessions/{id}/...`` and ``/viser/{id}/...`` by it, with no table to share.
:func:`route` is that rule; ``default`` and ids without a known tag belong to the home worker.
"""

from __future__ import annotations

import re
import secrets
from collections.abc import Mapping
from typing import Any

TAG = re.compile(r"^[a-z][a-z0-9]{0,7}$")
"""A worker's tag: a lowercase letter, then up to 7 lowercase letters or digits."""


def new_session_id(worker_id: str | None) -> str:
    """A fresh session id (128 random bits), prefixed with ``worker_id`` and ``-`` when set."""
    token = secrets.token_urlsafe(16)
    return f"{worker_id}-{token}" if worker_id else token


def tag_of(session_id: str) -> str | None:
    """The worker tag an id starts with (``w1`` of ``w1-...``), or None."""
    head, sep, _ = session_id.partition("-")
    return head if sep and TAG.match(head) else None


def route(session_id: str, tags: Mapping[str, Any] | set[str], home: str) -> str:
    """The worker holding ``session_id``: the one its tag names, else ``home``."""
    tag = tag_of(session_id)
    return tag if tag is not None and tag in tags else home
