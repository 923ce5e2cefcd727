"""A large study streams its results: the sweep's peak memory does not grow by the run.

Issue 31: "A 100,000-run study streams its results to disk with flat memory". Measured in fresh
processes (``resource.getrusage``'s peak RSS): after a small study has loaded every module, a study of
N runs raises the peak by some KiB, one of 4N runs (in another process) by some more; the difference
over the 3N runs between them is what a run adds. Holding each run's spec, outcome (its whole
configuration), future or table row costs kilobytes a run (4.1 KiB measured before the streaming).
Streamed, a run adds only its share of ``runs.mat``, which is written at the end from the table's
columns in memory: 23 numbers (184 bytes) and three text references, and scipy's conversion of
the column it writes; so under 1 KiB a run.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = r"""
import resource, sys, tempfile
from iwip_lab.cli.main import main
from iwip_lab.studies import sweep

sweep.CHUNK_RUNS = 100  # a bounded chunk, the same for both sizes

def study(n, out):
    argv = ["sweep", "--preset", "sim-s2", "--monte-carlo", str(n), "--uniform", "uncertainty.dI=0,300"]
    argv += ["--set", "sim.duration=0.002", "--no-plots", "--quiet", "--workers", "1", "--out", out]
    assert main(argv) == 0

with tempfile.TemporaryDirectory() as out:
    study(200, out)  # every module loaded, every kernel compiled or loaded, the allocator warm
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    study(int(sys.argv[1]), out)
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)

"""

N = 3000


def _peak_increase_kib(n_runs: int, tmp: Path) -> int:
    """KiB by which a study of ``n_runs`` raised a fresh process's peak RSS."""
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(n_runs)], capture_output=True, text=True, check=True, cwd=tmp
    )
    return int(proc.stdout.strip().splitlines()[-1])


@pytest.mark.integration  # a study in a subprocess
def test_a_run_of_a_large_study_adds_under_a_kib_to_its_peak_memory(tmp_path: Path) -> None:
    small = _peak_increase_kib(N, tmp_path)
    large = _peak_increase_kib(4 * N, tmp_path)
    per_run = (large - small) / (3 * N)
    assert per_run < 1.0, f"peak RSS rose {small} KiB for {N} runs and {large} KiB for {4 * N}: {per_run:.2f} KiB a run"
