"""The sweep's batch path (``sim_core/engine/batch.py``): every run's outcome equal, bit for bit, to the one-run path's."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from iwip_lab.studies import sweep
from sim_core.engine import batch


@pytest.mark.parametrize("n", [*range(1, 140), 255, 256, 257, 1000, 4097, 10_001, 65_537])
def test_pairwise_plan_sums_like_numpy(n: int) -> None:
    """Streaming the plan's leaves and additions gives np.sum's result (NumPy is the expectation)."""
    rng = np.random.default_rng(n)
    values = rng.standard_normal(n) * 10.0 ** rng.integers(-6, 6, n)
    plan = batch.pairwise_plan(n)
    sums: list[float] = []
    at = 0
    for size in plan:
        if size == 0:
            right = sums.pop()
            sums.append(sums.pop() + right)
            continue
        leaf = values[at : at + size]
        at += size
        if size < 8:
            total = 0.0
            for v in leaf:
                total += float(v)
        else:
            r = [float(v) for v in leaf[:8]]
            body = size - size % 8
            for i in range(8, body):
                r[i % 8] += float(leaf[i])
            total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
            for v in leaf[body:]:
                total += float(v)
        sums.append(total)
    assert at == n and len(sums) == 1
    assert sums[0] == float(np.sum(values))


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def _specs() -> list[sweep.RunSpec]:
    """A sample of rows: scenario 2's Monte Carlo, other laws, testbed sensors with noise and a
    motor, runs that diverge (at once and later) and a run of one step."""
    mc = sweep.monte_carlo_points(12, sweep.parse_uniform(["uncertainty.dI=0,300"]), seed=3)
    specs = list(sweep.build_study("sim-s2", mc, fixed={"sim.duration": 3.0}))  # a Study: made when read
    specs += sweep.build_study("sim-s2", [{}], ["stw", "smc", "rise", "lqr"], {"sim.duration": 2.0})
    specs += sweep.build_study("exp1-astw", [{"sim.seed": 7}, {"sim.seed": 8}], fixed={"sim.duration": 2.5})
    specs += sweep.build_study(
        "sim-s2", [{"sim.theta1_limit": 1.0}, {"sim.theta1_limit": 1.6}, {"sim.duration": 0.001}]
    )
    specs += sweep.build_study(
        "sim-s2", [{"uncertainty.dI": 900.0, "uncertainty.dm0": 900.0}], fixed={"sim.duration": 3.0}
    )
    return [
        sweep.RunSpec(i, s.label, s.config, s.values, s.preset, s.group, s.keep_log, s.reading)
        for i, s in enumerate(specs)
    ]


def test_batch_outcomes_equal_one_run_outcomes() -> None:
    specs = _specs()
    batched = sweep.execute_chunk(specs)
    statuses = set()
    for spec, got in zip(specs, batched, strict=True):
        want = sweep.execute(spec)
        statuses.add(want.status)
        assert got.metrics.keys() == want.metrics.keys(), spec.label
        for key, value in want.metrics.items():
            assert _same(got.metrics[key], value), (spec.label, key, got.metrics[key], value)
        assert _same(got.tail_max_abs_theta1, want.tail_max_abs_theta1), spec.label
        for name in ("index", "label", "controller", "status", "message", "t_end", "dt", "stable", "config", "values"):
            assert getattr(got, name) == getattr(want, name), (spec.label, name)
    assert statuses == {"ok", "diverged"}  # the sample holds both


def test_a_spec_that_keeps_its_log_runs_alone() -> None:
    spec = sweep.build_study("sim-s2", [{}], fixed={"sim.duration": 0.5}, keep_log=True)[0]
    (got,) = sweep.execute_chunk([spec])
    assert got.log is not None and got.log.shape[0] == 500


def test_a_study_streams_its_rows_to_disk_chunk_by_chunk(tmp_path: Path) -> None:
    """Each chunk's rows are on disk before the next chunk is taken (not at the study's end)."""
    keys = ["uncertainty.dI"]
    points = sweep.monte_carlo_points(6, sweep.parse_uniform(["uncertainty.dI=0,300"]), seed=5)
    specs = sweep.build_study("sim-s2", points, fixed={"sim.duration": 0.2})
    path = tmp_path / "runs.csv"
    on_disk: list[int] = []

    def watched(chunks: Iterator[list[sweep.RunOutcome]]) -> Iterator[list[sweep.RunOutcome]]:
        for chunk in chunks:
            on_disk.append(len(path.read_text().splitlines()) - 1)  # rows written before this chunk
            yield chunk

    header = sweep.table_header(keys)
    table = sweep.stream_table_csv(path, header, keys, watched(sweep.iter_batch(specs, workers=1, max_runs=2)))
    assert on_disk == [0, 2, 4]
    whole = tmp_path / "whole.csv"
    sweep.write_table_csv(whole, header, sweep.table_rows(sweep.run_batch(specs, workers=1), keys))
    assert path.read_text() == whole.read_text()
    assert table.column(0) == list(range(6))


@pytest.mark.integration  # a pool of two processes
def test_the_pool_gives_the_chunks_in_order() -> None:
    points = sweep.monte_carlo_points(9, sweep.parse_uniform(["uncertainty.dI=0,300"]), seed=6)
    specs = sweep.build_study("sim-s2", points, fixed={"sim.duration": 0.3})
    chunks = list(sweep.iter_batch(specs, workers=2, max_runs=2))
    assert [len(c) for c in chunks] == [2, 2, 2, 2, 1]  # 4 tasks a worker, of at most 2
    one = sweep.execute_chunk(specs)
    got = [o for c in chunks for o in c]
    assert [o.index for o in got] == list(range(9))
    assert [(o.metrics, o.message) for o in got] == [(o.metrics, o.message) for o in one]
