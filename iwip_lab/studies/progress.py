"""Progress of a batch of runs: a bar with count, rate and ETA on a terminal, nothing elsewhere or with --quiet."""

from __future__ import annotations

import sys
from typing import IO, Protocol

from tqdm import tqdm


class Outcome(Protocol):
    """What the bar shows of a finished run (``iwip_lab.studies.sweep.RunOutcome`` has it)."""

    label: str
    controller: str
    status: str


class RunProgress:
    """A :data:`~iwip_lab.studies.sweep.Progress` for :func:`~iwip_lab.studies.sweep.run_batch`: on a
    terminal (``stream.isatty()``) a tqdm bar (runs done / total, runs per second, time left, the last
    run's label and status); not on a terminal (a log file, a pipe, CI) or ``quiet``: nothing."""

    def __init__(self, desc: str, *, quiet: bool = False, stream: IO[str] | None = None) -> None:
        self.desc = desc
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = not quiet and self.stream.isatty()
        self._bar: tqdm | None = None

    def __call__(self, outcome: Outcome, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self._bar is None:
            self._bar = tqdm(total=total, desc=self.desc, unit="run", file=self.stream, dynamic_ncols=True)
        self._bar.set_postfix_str(f"{outcome.label} ({outcome.controller}): {outcome.status}", refresh=False)
        self._bar.update(done - self._bar.n)
        if done == total:
            self.close()

    def close(self) -> None:
        """End the bar (its last state stays on the terminal); a no-op if none was drawn."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
