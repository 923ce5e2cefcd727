"""A lab process killed with SIGKILL leaves no pool process behind (``server/jobs/heavy.py``'s
``pool_worker_start``, the initializer of the CSV formatter's and the job pool's processes,
both :class:`~server.jobs.heavy.WorkerPool`): before it, each such process waited on its queue for ever, reparented to init (found after
``tests/server/test_runlib_crash.py``'s ``kill -9``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration  # worker processes

ROOT = Path(__file__).resolve().parents[2]

# a stand-in for a lab process: a spawned pool with the lab's initializer, its worker's pid printed
_LAB = textwrap.dedent(
    """
    import os, time
    from server.jobs.heavy import WorkerPool

    if __name__ == "__main__":
        pool = WorkerPool(1)
        print(pool.submit(os.getpid).result(), flush=True)
        time.sleep(60)
    """
)


def _alive(pid: int) -> bool:
    """``pid`` runs (a zombie, only its exit status left for a parent that may never reap it,
    does not: told from ``/proc`` where there is one)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    if not Path("/proc").is_dir():
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):  # gone meanwhile (reaped between the open and the read: ESRCH)
        return False


@pytest.mark.timeout(60)
def test_a_pool_process_exits_once_its_lab_process_is_killed_with_sigkill() -> None:
    lab = subprocess.Popen([sys.executable, "-c", _LAB], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert lab.stdout is not None
        worker = int(lab.stdout.readline())
        assert worker != lab.pid and _alive(worker)
        time.sleep(1.0)  # (longer than its watch's period: it is not just slow to start)
        assert _alive(worker)  # a pool process lives as long as its lab process
        lab.send_signal(signal.SIGKILL)
        lab.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(worker), "the pool process outlived its lab process"
    finally:
        if lab.poll() is None:
            lab.kill()
            lab.wait()
        if "worker" in locals() and _alive(worker):
            os.kill(worker, signal.SIGKILL)


@pytest.mark.timeout(60)
def test_terminate_ends_a_job_in_flight_and_its_process() -> None:
    """``WorkerPool.terminate`` (the server's shutdown) ends a running job now, not when it would finish."""
    from concurrent.futures.process import BrokenProcessPool

    from server.jobs.heavy import WorkerPool

    pool = WorkerPool(1)
    try:
        worker = pool.submit(os.getpid).result(timeout=30)
        job = pool.submit(time.sleep, 600.0)
        time.sleep(0.2)  # (the job has reached the process)
        pool.terminate()
        with pytest.raises(BrokenProcessPool):
            job.result(timeout=10)  # far sooner than the job's 600 s
        deadline = time.monotonic() + 5.0
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(worker), "the pool process outlived terminate()"
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
