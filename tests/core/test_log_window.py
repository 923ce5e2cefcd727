"""The simulation's bounded log window: the rows kept are exactly the unbounded run's, rows not
released by ``keep_from`` are never dropped, views handed out stay valid, the buffer stays bounded."""

from __future__ import annotations

import numpy as np
import pytest

from sim_core import Simulation
from sim_core.engine import budget as B


def test_a_windowed_log_holds_the_unbounded_runs_rows_and_never_drops_kept_ones() -> None:
    full = Simulation()
    full.step(30_000)
    sim = Simulation()
    sim.window_rows = 2000
    rng = np.random.default_rng(3)
    views: list[tuple[int, np.ndarray, bytes]] = []
    while sim.k < 30_000:
        # the owner saved rows up to here (it only moves on, now and then by a lot)
        sim.keep_from = max(sim.keep_from, sim.k - int(rng.integers(0, 2500)))
        kept = sim.keep_from
        sim.step(min(int(rng.integers(1, 700)), 30_000 - sim.k))
        assert sim.log_start <= kept  # nothing the owner still needs was dropped
        assert np.array_equal(sim.log, full.log[sim.log_start : sim.k], equal_nan=True)
        assert sim._log.nbytes <= max(2 * 2000 + 2500, 2000 + 1024) * B.ROW_BYTES
        if rng.random() < 0.1:
            a = sim.k - 50
            views.append((a, sim.log_rows(a, sim.k), sim.log_rows(a, sim.k).tobytes()))
    assert sim.log_start > 20_000
    for a, view, before in views:  # buffers are replaced, never rewritten: old views keep their rows
        assert view.tobytes() == before == full.log[a : a + view.shape[0]].tobytes()
    with pytest.raises(ValueError, match="not within"):
        sim.log_rows(0, 10)


def test_without_a_window_every_row_stays() -> None:
    sim = Simulation()
    sim.keep_from = 10**9
    sim.step(5000)
    assert sim.log_start == 0 and sim.log.shape[0] == 5000


def test_a_windowed_log_is_reserved_once_and_never_copied_while_it_fills() -> None:
    """Doubling a growing log copied every session's rows at the same moments (30 sessions started
    together stalled their worker, RTF 0.977 in the classroom bench): with a window the buffer is
    reserved at the window's size on the first growth and keeps its identity until the window fills."""
    sim = Simulation()
    sim.window_rows = 50_000
    sim.keep_from = 10**9  # the owner never saves: nothing may be dropped
    sim.step(2000)  # past the initial 1024-row buffer: the first growth
    buffer = sim._log
    assert buffer.shape[0] == 50_000 + 50_000 // 2
    for _ in range(24):
        sim.step(2000)
        assert sim._log is buffer  # no new buffer, no copy of the rows so far
    assert sim.k == 50_000 and sim.log_start == 0


def test_without_a_window_the_owners_row_budget_is_reserved_once_and_never_copied() -> None:
    """A session without a run library keeps every row, within its row budget (``max_rows``):
    doubling copied its whole log on the stepping thread (15 ms at 40 s of 1 kHz, and doubling),
    so the buffer is now reserved at the budget on the first growth; its rows are a plain run's."""
    full = Simulation()
    full.step(40_000)
    sim = Simulation()
    sim.max_rows = 40_000
    sim.step(2000)  # past the initial 1024-row buffer: the first growth
    buffer = sim._log
    assert buffer.shape[0] == 40_000
    for _ in range(19):
        sim.step(2000)
        assert sim._log is buffer  # no new buffer, no copy of the rows so far
    assert np.array_equal(sim.log, full.log, equal_nan=True)


def test_a_budget_that_cannot_be_mapped_at_once_grows_by_doubling(monkeypatch: pytest.MonkeyPatch) -> None:
    from sim_core.engine import pages

    full = Simulation()
    full.step(5000)
    sim = Simulation()
    sim.max_rows = 10**7
    asked: list[int] = []
    plain = pages.empty_log

    def refusing(rows: int, columns: int) -> np.ndarray:
        asked.append(rows)
        if rows >= 1_000_000:
            raise OSError(12, "Cannot allocate memory")
        return plain(rows, columns)

    monkeypatch.setattr(pages, "empty_log", refusing)
    while sim.k < 5000:
        sim.step(500)
    # each growth asks for the whole budget first, is refused, and doubles (as without a budget)
    assert asked == [10**7, 2048, 10**7, 4096, 10**7, 8192]
    assert np.array_equal(sim.log, full.log, equal_nan=True)
