"""Batch studies: grids and Monte Carlo samples over configuration keys, on local cores or Dask.

A study is a list of :class:`RunSpec` (a complete set of configuration overrides plus the
values that vary). :func:`run_batch` executes them on a process pool (all local cores by
default) or on a Dask distributed scheduler and returns one :class:`RunOutcome` per spec in
the specs' order, whatever order they finished in: each run is deterministic (its
configuration includes ``sim.seed``), so the same study gives the same table on any backend.

``iwip-lab sweep`` (:func:`main`) builds a study from a preset, writes ``runs.csv`` (one row
per run: the varied values, the controller, the status, whether it succeeded and every
metric of :func:`sim_core.metrics.compute`), ``runs.mat``, ``study.json`` and summary plots.

A run *succeeds* (is *stable*) when it did not diverge and |theta1| stayed below
``STABLE_BAND`` = 0.05 rad over its last ``STABLE_WINDOW`` = 2 s.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from iwip_lab.studies.local_pool import BATCH_PRELOAD, LocalPool
from iwip_lab.studies.progress import RunProgress
from iwip_lab.studies.study_specs import ChunkResolver, MonteCarloPoints, RunSpec, Study
from iwip_lab.studies.table_columns import TableColumns
from sim_core import Simulation
from sim_core import metrics as metrics_mod
from sim_core.config.readings import DEFAULT_READING, load_reading
from sim_core.config.schema import ConfigError
from sim_core.config.values import REGISTRY, pack, validate
from sim_core.engine import backends, batch
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import STATUS_TEXT

STABLE_BAND = 0.05  # rad
STABLE_WINDOW = 2.0  # s
METRIC_KEYS: tuple[str, ...] = tuple(metrics_mod.compute(np.zeros((2, Lo.N_L)), 1.0))
"""The keys of :func:`sim_core.metrics.compute`, in its order."""


@dataclass
class RunOutcome:
    """The result of a :class:`RunSpec`: status, metrics and (if asked) the log."""

    index: int
    label: str
    group: str
    preset: str | None
    controller: str
    values: dict[str, Any]
    status: str  # "ok" or "diverged"
    message: str
    t_end: float  # s
    dt: float  # s
    metrics: dict[str, Any]
    tail_max_abs_theta1: float  # rad, max |theta1| over the last STABLE_WINDOW s
    stable: bool
    config: dict[str, Any]
    wall: float  # s, wall time of the run (not part of any table: it varies)
    log: np.ndarray | None = None


def tail_max_abs(log: np.ndarray, dt: float, column: int = Lo.L_TH1, seconds: float = STABLE_WINDOW) -> float:
    """Max |log[:, column]| over the last ``seconds`` s of ``log`` (all of it if shorter)."""
    if log.shape[0] == 0:
        return math.nan
    n = max(1, round(seconds / dt))
    return float(np.max(np.abs(log[-n:, column])))


def execute(spec: RunSpec) -> RunOutcome:
    """Run ``spec`` to its ``sim.duration`` (or until it diverges) and measure it."""
    t0 = time.perf_counter()
    sim = Simulation(spec.config, preset=spec.preset, reading=spec.reading)
    sim.run()
    wall = time.perf_counter() - t0
    log = sim.log
    tail = tail_max_abs(log, sim.dt)
    return RunOutcome(
        index=spec.index,
        label=spec.label,
        group=spec.group,
        preset=spec.preset,
        controller=str(sim.config["controller.name"]),
        values=dict(spec.values),
        status="diverged" if sim.diverged else "ok",
        message=(sim.diverged_reason or "diverged") if sim.diverged else f"ran to t = {sim.t:.4f} s",
        t_end=sim.t,
        dt=sim.dt,
        metrics=metrics_mod.compute(log, sim.dt, **metrics_mod.options(sim.config)),
        tail_max_abs_theta1=tail,
        stable=(not sim.diverged) and bool(tail < STABLE_BAND),
        config=dict(sim.config),
        wall=wall,
        log=log.copy() if spec.keep_log else None,
    )


def execute_chunk(specs: Sequence[RunSpec]) -> list[RunOutcome]:
    """Run several specs (one task of a pool or of a Dask worker), in their order: those that keep
    no log and use the kernel's own law in one call of the batch kernel (``sim_core/engine/batch.py``,
    the same numbers as :func:`execute`), the others by :func:`execute`."""
    done: dict[int, RunOutcome] = {}
    batched: list[tuple[int, RunSpec, dict[str, Any]]] = []
    resolved = ChunkResolver()
    for i, spec in enumerate(specs):
        cfg = resolved(spec)
        if spec.keep_log or cfg["controller.backend"] != backends.KERNEL:
            done[i] = execute(spec)
        else:
            batched.append((i, spec, cfg))
    if batched:
        done.update(zip((i for i, _, _ in batched), _execute_batched([(s, c) for _, s, c in batched]), strict=True))
    return [done[i] for i in range(len(specs))]


def _execute_batched(runs: Sequence[tuple[RunSpec, dict[str, Any]]]) -> list[RunOutcome]:
    """Outcomes of (spec, resolved configuration) pairs run in one call of the batch kernel."""
    p_rows = np.stack([pack(cfg) for _, cfg in runs])
    starts = [batch.initial_arrays(cfg) for _, cfg in runs]
    dts = [float(p[Lo.P_DT]) for p in p_rows]
    options = [metrics_mod.options(cfg) for _, cfg in runs]
    out = np.empty((len(runs), batch.N_B))
    t0 = time.perf_counter()
    batch.run_rows(
        p_rows,
        np.stack([x for x, _, _ in starts]),
        np.stack([c for _, c, _ in starts]),
        np.array([seed for _, _, seed in starts], dtype=np.uint64),
        np.array([round(float(cfg["sim.duration"]) / dt) for (_, cfg), dt in zip(runs, dts, strict=True)]),
        np.array([max(1, round(STABLE_WINDOW / dt)) for dt in dts]),
        np.array([o["settling_band"] for o in options]),
        out,
    )
    wall = (time.perf_counter() - t0) / len(runs)
    outcomes = []
    for (spec, cfg), dt, opt, row in zip(runs, dts, options, out, strict=True):
        n, status = int(row[batch.B_DONE]), int(row[batch.B_STATUS])
        diverged = status != Lo.STATUS_OK
        tail = float(row[batch.B_TAIL]) if n else math.nan
        outcomes.append(
            RunOutcome(
                index=spec.index,
                label=spec.label,
                group=spec.group,
                preset=spec.preset,
                controller=str(cfg["controller.name"]),
                values=dict(spec.values),
                status="diverged" if diverged else "ok",
                message=f"diverged at t = {n * dt:.4f} s: {STATUS_TEXT[status]}"
                if diverged
                else f"ran to t = {n * dt:.4f} s",
                t_end=n * dt,
                dt=dt,
                metrics=batch.metrics_of(row, dt, opt["settling_dwell"]),
                tail_max_abs_theta1=tail,
                stable=(not diverged) and bool(tail < STABLE_BAND),
                config=dict(cfg),
                wall=wall,
            )
        )
    return outcomes


Progress = Callable[[RunOutcome, int, int], None]


CHUNK_RUNS = 2000
"""Most runs in one task: a task's outcomes are what a worker sends back at once (and what a
streamed study holds before writing them)."""
IN_FLIGHT = 2
"""Tasks submitted ahead per worker: what a study holds at once is this many chunks a worker, its
specs and outcomes, whatever its number of runs."""


def chunk_bounds(n_runs: int, workers: int, per_worker: int = 4, max_runs: int | None = None) -> list[range]:
    """Runs ``0..n_runs-1`` split into about ``per_worker`` tasks per worker, of at most ``max_runs``
    (None: :data:`CHUNK_RUNS`), in order."""
    size = min(max_runs or CHUNK_RUNS, max(1, math.ceil(n_runs / max(1, workers * per_worker))))
    return [range(i, min(i + size, n_runs)) for i in range(0, n_runs, size)]


def chunked(
    specs: Sequence[RunSpec], workers: int, per_worker: int = 4, max_runs: int | None = None
) -> list[list[RunSpec]]:
    """``specs`` split as :func:`chunk_bounds` says, each chunk a list."""
    return [list(specs[r.start : r.stop]) for r in chunk_bounds(len(specs), workers, per_worker, max_runs)]


def default_workers() -> int:
    """All local cores."""
    return os.cpu_count() or 1


def warm_kernel() -> None:
    """Compile the kernels (one run's and the batch's) here, or load them from numba's cache, before
    starting workers.

    On a cold cache each worker would otherwise compile them at the same time (tens of s each
    on this 2-core machine); after this they load the cache that this process wrote.
    """
    Simulation({"sim.duration": 0.0}).step(1)
    warm_batch()


def warm_batch() -> None:
    """:func:`warm_kernel` for the batch kernel only (what a study whose runs keep no log runs)."""
    execute_chunk([RunSpec(0, "warm", {"sim.duration": 0.001})])


def run_batch(
    specs: Sequence[RunSpec],
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> list[RunOutcome]:
    """Execute ``specs`` and return their outcomes sorted by ``index``.

    ``scheduler``: a Dask distributed address (``tcp://host:port``); otherwise a process
    pool of ``workers`` processes (default: all local cores; 1 runs in this process).
    ``progress(outcome, done, total)`` is called as each run completes.
    """
    outcomes = [o for chunk in iter_batch(specs, workers, scheduler, progress) for o in chunk]
    return sorted(outcomes, key=lambda o: o.index)


def iter_batch(
    specs: Sequence[RunSpec],
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
    max_runs: int | None = None,
    pool: LocalPool | None = None,
) -> Iterator[list[RunOutcome]]:
    """The outcomes of ``specs`` chunk by chunk (tasks of at most ``max_runs``, None:
    :data:`CHUNK_RUNS`), in the specs' order; a chunk's specs are read from ``specs`` when it is
    submitted, at most :data:`IN_FLIGHT` chunks a worker ahead of the one yielded (see
    :func:`run_batch` for the rest). ``pool``: a pool already started to use (its workers), else
    one of ``workers`` is started here when more than one is asked for."""
    workers = pool.workers if pool is not None else workers or default_workers()
    if scheduler:
        warm_kernel()  # (a pool's workers load the kernels in its fork server: nothing to do here)
        chunks: Iterator[list[RunOutcome]] = _run_dask(specs, scheduler, max_runs)
    elif workers == 1 or len(specs) <= 1:
        chunks = (execute_chunk(list(specs[r.start : r.stop])) for r in chunk_bounds(len(specs), 1, max_runs=max_runs))
    else:
        chunks = _run_pool(specs, workers, max_runs, pool)
    done = 0
    for outs in chunks:
        for o in outs:
            done += 1
            if progress:
                progress(o, done, len(specs))
        yield outs


def _in_order(
    specs: Sequence[RunSpec], bounds: Sequence[range], submit: Callable[[list[RunSpec]], Any], ahead: int
) -> Iterator[list[RunOutcome]]:
    """Each chunk's outcomes in order (``submit(chunk)`` returns a future), with at most ``ahead``
    chunks submitted and not yet yielded."""
    pending: deque[Any] = deque()
    submitted = 0
    for i in range(len(bounds)):
        while submitted < len(bounds) and submitted < i + ahead:
            r = bounds[submitted]
            pending.append(submit(list(specs[r.start : r.stop])))
            submitted += 1
        yield pending.popleft().result()


def _run_pool(
    specs: Sequence[RunSpec], workers: int, max_runs: int | None, pool: LocalPool | None
) -> Iterator[list[RunOutcome]]:
    bounds = chunk_bounds(len(specs), workers, max_runs=max_runs)
    if pool is not None:
        yield from _in_order(specs, bounds, lambda c: pool.submit(execute_chunk, c), IN_FLIGHT * workers)
        return
    with LocalPool(min(workers, len(bounds))) as own:
        yield from _in_order(specs, bounds, lambda c: own.submit(execute_chunk, c), IN_FLIGHT * own.workers)


def _run_dask(specs: Sequence[RunSpec], address: str, max_runs: int | None) -> Iterator[list[RunOutcome]]:
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - dev extra not installed
        raise ConfigError(
            "--scheduler", f"Dask distributed is not installed ({exc}); pip install 'dask[distributed]'"
        ) from None
    try:
        client = Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise ConfigError("--scheduler", f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    try:
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        bounds = chunk_bounds(len(specs), n_workers, max_runs=max_runs)
        yield from _in_order(
            specs, bounds, lambda c: client.submit(execute_chunk, c, pure=False), IN_FLIGHT * n_workers
        )
    finally:
        client.close()


# ---------------------------------------------------------------------- studies


def parse_grid(items: Sequence[str]) -> list[tuple[str, list[Any]]]:
    """``KEY=v1,v2,...`` items to (key, validated values); raises ConfigError naming the key."""
    axes: list[tuple[str, list[Any]]] = []
    for item in items:
        key, text = _split(item, "--grid")
        values = [validate(key, v) for v in text.split(",") if v.strip()]
        if not values:
            raise ConfigError(key, "--grid needs at least one value")
        if key in (k for k, _ in axes):
            raise ConfigError(key, "given twice")
        axes.append((key, values))
    return axes


def parse_uniform(items: Sequence[str]) -> list[tuple[str, float, float]]:
    """``KEY=lo,hi`` items to (key, lo, hi) of float keys; raises ConfigError naming the key."""
    out: list[tuple[str, float, float]] = []
    for item in items:
        key, text = _split(item, "--uniform")
        if REGISTRY.spec(key).kind != "float":
            raise ConfigError(key, f"--uniform needs a float key, this one is {REGISTRY.spec(key).kind}")
        parts = [p for p in text.split(",") if p.strip()]
        if len(parts) != 2:
            raise ConfigError(key, f"--uniform expects KEY=lo,hi, got {text!r}")
        lo, hi = (float(validate(key, p)) for p in parts)
        if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
            raise ConfigError(key, f"--uniform needs finite lo < hi, got {lo!r}, {hi!r}")
        if key in (k for k, _, _ in out):
            raise ConfigError(key, "given twice")
        out.append((key, lo, hi))
    return out


def _split(item: str, option: str) -> tuple[str, str]:
    if "=" not in item:
        raise ConfigError(option, f"expected KEY=VALUES, got {item!r}")
    key, text = item.split("=", 1)
    key = key.strip()
    REGISTRY.spec(key)  # unknown key -> ConfigError naming it
    return key, text


def grid_points(axes: Sequence[tuple[str, Sequence[Any]]]) -> list[dict[str, Any]]:
    """The Cartesian product of the axes (last axis fastest)."""
    keys = [k for k, _ in axes]
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in axes))]


def monte_carlo_points(n: int, ranges: Sequence[tuple[str, float, float]], seed: int) -> MonteCarloPoints:
    """``n`` points drawn uniformly in the ranges by NumPy's PCG64 seeded with ``seed`` (made when read)."""
    return MonteCarloPoints(n, ranges, seed)


def build_study(
    preset: str,
    points: Sequence[Mapping[str, Any]],
    controllers: Sequence[str] = (),
    fixed: Mapping[str, Any] | None = None,
    keep_log: bool = False,
    reading: str | None = None,
) -> Study:
    """One spec per (point, controller), point-major (made when read: :class:`Study`); every
    configuration validated now.

    ``controllers`` empty: the preset's own (or a point's ``controller.name``). Each run is the
    scenario (preset, controller, reading; None: the default reading) by
    :mod:`sim_core.config.scenario`'s rule, with ``fixed`` and then the point on top.
    """
    reading = load_reading(DEFAULT_READING if reading is None else reading).name
    ctrls: list[str | None] = [validate("controller.name", c) for c in controllers] or [None]
    study = Study(preset, points, ctrls, fixed or {}, keep_log, reading)
    study.check()  # cross-field checks and each run's log budget, naming the key, before any run
    return study


# ---------------------------------------------------------------------- tables


def table_header(value_keys: Sequence[str]) -> list[str]:
    """Columns of ``runs.csv``."""
    return ["run", *value_keys, "controller", "status", "success", "tail_max_abs_theta1", *METRIC_KEYS, "message"]


def table_rows(outcomes: Iterable[RunOutcome], value_keys: Sequence[str]) -> list[list[Any]]:
    """Rows of ``runs.csv`` (None: no value, e.g. the settling time of a run that never settles)."""
    rows = []
    for o in outcomes:
        rows.append(
            [
                o.index,
                *(o.values.get(k) for k in value_keys),
                o.controller,
                o.status,
                int(o.stable),
                o.tail_max_abs_theta1,
                *(o.metrics.get(k) for k in METRIC_KEYS),
                o.message,
            ]
        )
    return rows


def csv_cell(v: Any) -> str:
    """A value as written in the CSV: floats exactly (shortest round-trip repr), None empty."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_table_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Write a table with the csv module (quoting where needed)."""
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for row in rows:
            w.writerow([csv_cell(v) for v in row])


def stream_table_csv(
    path: Path,
    header: Sequence[str],
    value_keys: Sequence[str],
    chunks: Iterable[Sequence[RunOutcome]],
    capacity: int = 1024,
) -> TableColumns:
    """Write ``runs.csv`` as the chunks of outcomes come (each chunk's rows written and flushed
    before the next is awaited: a long study's finished rows are on disk while it runs); returns
    the table as typed columns (about 0.2 kB a run: no row or outcome is held)."""
    import csv

    rows = TableColumns(len(header), capacity)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        fh.flush()
        for chunk in chunks:
            new = table_rows(chunk, value_keys)
            w.writerows([csv_cell(v) for v in row] for row in new)
            fh.flush()
            rows.add(new)
    return rows


def _keep(chunks: Iterable[list[RunOutcome]], kept: list[RunOutcome] | None) -> Iterator[list[RunOutcome]]:
    """``chunks`` passed on; each outcome also appended to ``kept`` unless it is None."""
    for chunk in chunks:
        if kept is not None:
            kept.extend(chunk)
        yield chunk


# ---------------------------------------------------------------------- command


def _study_args(args: Any) -> tuple[list[tuple[str, list[Any]]], list[tuple[str, float, float]], dict[str, Any]]:
    """The command's grid axes, uniform ranges and fixed values, validated (ConfigError naming the option)."""
    grid = parse_grid(args.grid or [])
    uniform = parse_uniform(args.uniform or [])
    if args.monte_carlo is not None and grid:
        raise ConfigError("--grid", "use either --grid or --monte-carlo, not both")
    if uniform and args.monte_carlo is None:
        raise ConfigError("--uniform", "needs --monte-carlo N")
    if args.monte_carlo is not None:
        if args.monte_carlo < 1:
            raise ConfigError("--monte-carlo", f"needs N >= 1, got {args.monte_carlo}")
        if not uniform:
            raise ConfigError("--monte-carlo", "needs at least one --uniform KEY=lo,hi")
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", f"needs N >= 1, got {args.workers}")
    fixed: dict[str, Any] = {}
    for item in args.set or []:
        key, text = _split(item, "--set")
        fixed[key] = validate(key, text)
    return grid, uniform, fixed


def main(args: Any) -> int:
    """``iwip-lab sweep``: see the module docstring; ``args`` from the CLI parser."""
    grid, uniform, fixed = _study_args(args)
    workers = args.workers or default_workers()
    points = args.monte_carlo if args.monte_carlo is not None else math.prod(len(v) for _, v in grid)
    runs = points * max(1, len([c for c in (args.controller or "").split(",") if c.strip()]))
    # the local pool started first: its fork server loads the kernels while the study is built and checked
    early = workers > 1 and runs > 1 and not args.scheduler
    # (its workers preload the batch kernel only: a sweep keeps no log; 0.5 s sooner at work)
    with LocalPool(min(workers, runs), preload=BATCH_PRELOAD) if early else contextlib.nullcontext() as pool:
        return _sweep(args, grid, uniform, fixed, workers, pool)


def _sweep(
    args: Any,
    grid: list[tuple[str, list[Any]]],
    uniform: list[tuple[str, float, float]],
    fixed: dict[str, Any],
    workers: int,
    pool: LocalPool | None,
) -> int:
    """The study of :func:`main`'s validated options, run on ``pool`` (None: as ``iter_batch`` decides)."""
    from sim_core.io import matio

    controllers = [c.strip() for c in (args.controller or "").split(",") if c.strip()]
    points: Sequence[Mapping[str, Any]]
    if args.monte_carlo is not None:
        points = monte_carlo_points(args.monte_carlo, uniform, args.seed)
        value_keys = [k for k, _, _ in uniform]
    else:
        points = grid_points(grid)
        value_keys = [k for k, _ in grid]
    specs = build_study(args.preset, points, controllers, fixed, reading=args.reading)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{workers} local process(es)"
    quiet = bool(getattr(args, "quiet", False))
    if not quiet:
        print(f"sweep: {len(specs)} runs of preset {args.preset} on {where}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    progress = RunProgress("sweep", quiet=quiet)
    header = table_header(value_keys)
    kept: list[RunOutcome] = []  # only for the plots
    chunks = iter_batch(specs, workers=workers, scheduler=args.scheduler, progress=progress, pool=pool)
    kept_chunks = _keep(chunks, kept if not args.no_plots else None)
    table = stream_table_csv(out / "runs.csv", header, value_keys, kept_chunks, capacity=len(specs))
    wall = time.perf_counter() - t0
    outcomes_n, ok = table.n, sum(int(v) for v in table.column(len(value_keys) + 3))
    study = {
        "preset": args.preset,
        "reading": specs[0].reading if specs else args.reading,
        "controllers": list(dict.fromkeys(str(v) for v in table.column(len(value_keys) + 1))),
        "mode": "monte-carlo" if args.monte_carlo is not None else "grid",
        "grid": {k: v for k, v in grid},
        "uniform": {k: [lo, hi] for k, lo, hi in uniform},
        "n": args.monte_carlo,
        "seed": args.seed,
        "set": fixed,
        "runs": outcomes_n,
        "success_criterion": f"not diverged and |theta1| < {STABLE_BAND} rad over the last {STABLE_WINDOW} s",
    }
    (out / "study.json").write_text(json.dumps(study, indent=2, default=str) + "\n")
    matio.save_columns(
        out / "runs.mat",
        header,
        table.data(),
        meta={"preset": args.preset, "controllers": ",".join(study["controllers"]), "mode": study["mode"]},
    )
    if not args.no_plots:
        from iwip_lab.studies import figures  # (matplotlib: 1.3 s of imports, only for the plots)

        figures.sweep_summary(kept, value_keys, out)
    print(
        f"sweep: {outcomes_n} runs in {wall:.1f} s, {ok} succeeded; wrote {out / 'runs.csv'}, {out / 'runs.mat'}"
        + ("" if args.no_plots else f" and plots in {out}"),
    )
    return 0
