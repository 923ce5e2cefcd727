"""The batch progress bar: count, rate, time left and the last run on a terminal; silent elsewhere."""

from __future__ import annotations

import io
import re
from dataclasses import dataclass

from iwip_lab.studies.progress import RunProgress


class Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


@dataclass
class Done:
    label: str
    controller: str = "astw"
    status: str = "ok"


def test_on_a_terminal_the_bar_counts_runs_with_rate_and_eta() -> None:
    tty = Terminal()
    bar = RunProgress("sweep", stream=tty)
    for i in range(1, 4):
        bar(Done(f"run {i}"), i, 3)
    text = tty.getvalue()
    last = re.split(r"[\r\n]", text.rstrip())[-1]
    assert last.startswith("sweep: 100%") and "3/3" in last
    assert re.search(r"\d+(\.\d+)?(run/s|s/run)", last)  # the rate
    assert re.search(r"\[\d\d:\d\d<\d\d:\d\d", last)  # elapsed < remaining
    assert "run 3 (astw): ok" in last
    assert text.endswith("\n")  # closed on the last run


def test_quiet_or_not_a_terminal_writes_nothing() -> None:
    for bar, stream in (
        (lambda s: RunProgress("sweep", quiet=True, stream=s), Terminal()),
        (lambda s: RunProgress("sweep", stream=s), io.StringIO()),
    ):
        progress = bar(stream)
        progress(Done("a"), 1, 2)
        progress(Done("b"), 2, 2)
        assert stream.getvalue() == ""
