"""CPU time and memory of a lab process, summed or by role (the loop, named threads), from /proc.

The roles: the lab process's main thread (its event loop: the tick, requests, the WebSocket
sends), the lab's own threads by the OS name they give themselves (``sim_core.engine.os_thread``:
the run library's writer, the 3D scene), its other threads (pools, uvicorn's) and its child
processes.
"""

from __future__ import annotations

import collections
import os

LOOP, OTHER, CHILDREN = "the loop", "other threads", "child processes"
NAMED = {  # the OS names the lab's threads give themselves (15 bytes at most) -> the role
    "iwip-runlib-wri": "run library writers",
    "iwip-scene": "3D scenes",
}
ROLES = (LOOP, *NAMED.values(), OTHER, CHILDREN)
TICKS = os.sysconf("SC_CLK_TCK")  # /proc's CPU times are in these per s


def _stat(path: str) -> tuple[str, int, float, float] | None:
    """(name, parent pid, user s, system s) from a /proc ``stat`` file, None if gone."""
    try:
        with open(path) as fh:
            text = fh.read()
    except OSError:
        return None
    head, _, tail = text.rpartition(")")
    fields = tail.split()
    try:
        return head.partition("(")[2], int(fields[1]), int(fields[11]) / TICKS, int(fields[12]) / TICKS
    except (IndexError, ValueError):
        return None


def tree(pid: int) -> list[int]:
    """``pid`` and its descendants."""
    children: dict[int, list[int]] = collections.defaultdict(list)
    for name in os.listdir("/proc"):
        if name.isdigit() and (s := _stat(f"/proc/{name}/stat")) is not None:
            children[s[1]].append(int(name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


def cpu_and_rss(pids: list[int]) -> tuple[float, float]:
    """(user + system CPU s, RSS MiB) summed over ``pids`` (those still alive)."""
    cpu = rss = 0.0
    for pid in pids:
        s = _stat(f"/proc/{pid}/stat")
        if s is None:
            continue
        cpu += s[2] + s[3]
        try:
            with open(f"/proc/{pid}/statm") as fh:
                rss += int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
        except (OSError, IndexError, ValueError):
            continue
    return cpu, rss


def by_role(pids: list[int], top: int) -> dict[str, tuple[float, float]]:
    """(user s, system s) so far of every role (module docstring) over the live ``pids``:
    the lab process ``top`` (by thread) and its descendants (child processes)."""
    spent: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0])
    for pid in pids:
        if pid != top:
            s = _stat(f"/proc/{pid}/stat")
            if s is not None:
                spent[CHILDREN][0] += s[2]
                spent[CHILDREN][1] += s[3]
            continue
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            s = _stat(f"/proc/{pid}/task/{tid}/stat")
            if s is None:
                continue
            role = LOOP if int(tid) == pid else NAMED.get(s[0], OTHER)
            spent[role][0] += s[2]
            spent[role][1] += s[3]
    return {role: (u, s) for role, (u, s) in spent.items()}


def spent_between(
    before: dict[str, tuple[float, float]], after: dict[str, tuple[float, float]]
) -> dict[str, tuple[float, float]]:
    """(user s, system s) of each role between two :func:`by_role` looks (a thread that ended
    meanwhile is missing from ``after``: never below 0)."""
    out = {}
    for role in ROLES:
        u0, s0 = before.get(role, (0.0, 0.0))
        u1, s1 = after.get(role, (0.0, 0.0))
        out[role] = (max(0.0, u1 - u0), max(0.0, s1 - s0))
    return out
