"""The OS thread names (sim_core/engine/os_thread.py) and the CPU by role read from /proc (bench/proc_cpu.py).

A child process burns a known CPU time in a thread named as the lab's run library writer and
another in its main thread; the roles must carry those times (the kernel's own accounting,
read once more through /proc/<pid>/stat for the whole process).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from bench import proc_cpu
from sim_core.engine.os_thread import name_os_thread

BURN = textwrap.dedent(
    """
    import sys, threading, time
    from sim_core.engine.os_thread import name_os_thread

    def burn(seconds):
        end = time.thread_time() + seconds
        while time.thread_time() < end:
            pass

    burnt = threading.Event()

    def named():
        name_os_thread("iwip-runlib-writer")
        burn(0.6)
        burnt.set()
        sys.stdin.read()  # (alive until the test has looked)

    threading.Thread(target=named, daemon=True).start()
    burnt.wait()
    burn(0.3)
    print("done", flush=True)
    sys.stdin.read()
    """
)


def test_a_thread_takes_the_os_name_it_gives_itself() -> None:
    seen: list[str] = []

    def body() -> None:
        assert name_os_thread("iwip-a-very-long-thread-name")
        seen.append(Path(f"/proc/self/task/{threading.get_native_id()}/comm").read_text().strip())

    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert seen == ["iwip-a-very-lon"]  # (the kernel keeps 15 bytes)


@pytest.mark.integration  # a subprocess burning CPU
def test_the_cpu_of_a_named_thread_and_of_the_main_thread_go_to_their_roles() -> None:
    root = Path(__file__).resolve().parents[2]
    child = subprocess.Popen(
        [sys.executable, "-c", BURN], cwd=root, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "done"
        roles = proc_cpu.spent_between({}, proc_cpu.by_role([child.pid], child.pid))
        ticks = sum(int(x) for x in Path(f"/proc/{child.pid}/stat").read_text().rpartition(")")[2].split()[11:13])
        whole = ticks / os.sysconf("SC_CLK_TCK")  # s: the kernel's own total for the process
        summed, rss = proc_cpu.cpu_and_rss(proc_cpu.tree(child.pid))
        assert child.pid in proc_cpu.tree(os.getpid())  # (this process's descendants)
    finally:
        assert child.stdin is not None
        child.stdin.close()
        child.wait(10)
    named, loop = sum(roles["run library writers"]), sum(roles[proc_cpu.LOOP])
    assert 0.55 <= named <= 0.8  # the named thread's 0.6 s
    assert 0.25 <= loop <= 0.3 + 2.0  # the main thread's 0.3 s and the interpreter's start
    assert sum(roles[proc_cpu.CHILDREN]) == 0.0  # (it started no process)
    assert abs(sum(sum(v) for v in roles.values()) - whole) <= 0.05  # every thread counted once
    assert abs(summed - whole) <= 0.05 and 5 < rss < 500  # (RSS MiB: one interpreter's)
