"""``iwip-lab reproduce``: the paper's scenarios, figures, Table 1 and claims in one command.

Runs (from the presets, through :func:`iwip_lab.studies.sweep.run_batch`'s process pool):

- scenario 1 case 1: the variants of ``sim-s1-case1`` ((omega1, gamma1) pairs), Fig. 3;
- scenario 1 case 2: the variants of ``sim-s1-case2`` ((mu, eps) pairs), Fig. 4;
- scenario 2: the variants of ``sim-s2`` (uncertainty on I and m0), Fig. 5;
- scenario 3: ``sim-s3-astw`` and ``sim-s3-stw`` under D(z2, t), Fig. 6;
- experiment 1: ``exp1-{smc,stw,rise,astw}`` on the testbed model, Fig. 8;
- experiment 2: ``exp2-*``, the same with the push at 20 s, Fig. 9;
- experiment 1 again with ideal sensors (the chattering claim tells switching from noise);
- experiments 1 and 2 again on each of the nine other noise seeds of
  :data:`~iwip_lab.studies.claims_seeds.SEEDS` (``sim.seed`` 2-10; the lab's is 1), one seed at a
  time, their logs dropped once the experiment claims are evaluated on them: each experiment claim
  keeps its verdict on the lab's seed and reports its spread over the ten
  (:mod:`iwip_lab.studies.claims_seeds`);
- scenarios 1 and 3 and the experiments again at twice each run's length, their logs dropped once
  the claims are evaluated on them: a verdict that changes is fragile
  (:mod:`iwip_lab.studies.claims_length`).

Writes to ``--out``: ``report.md`` and ``report.html`` (the claims with their verdicts,
criteria and numbers, Table 1, the figures, every run), ``table1.csv`` and ``table1.md``
(ISE in rad^2 s and IAE in rad s of each controller in both experiments), ``claims.json``,
``runs.csv`` and ``figures/*.png``. ``--quick`` shortens the runs (for tests). The report's content and
files are :mod:`iwip_lab.studies.reproduce_report`'s, its rendering :mod:`iwip_lab.studies.report_render`'s.
"""

from __future__ import annotations

import datetime
import functools
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from iwip_lab.studies import claims as claims_mod
from iwip_lab.studies import remark1
from iwip_lab.studies.claim_criteria import Claim, Results
from iwip_lab.studies.claims_length import LENGTH_GROUPS, LONG_LABEL, RUN_LENGTH_FACTOR, with_length
from iwip_lab.studies.claims_seeds import EXTRA_SEEDS, SEED_GROUPS, experiment_claims, merge_seeds
from iwip_lab.studies.progress import RunProgress
from iwip_lab.studies.readings_matrix import (
    MATRIX_RUNS_HEADER,
    claims_json,
    matrix_blocks,
    matrix_runs_rows,
    run_readings,
)
from iwip_lab.studies.reproduce_report import EXPERIMENT_CONTROLLERS, FigureInfo, scenario_blocks, write_outputs
from iwip_lab.studies.s2_family import family_plants
from iwip_lab.studies.sweep import RunOutcome, RunSpec, default_workers, write_table_csv
from sim_core import ConfigError
from sim_core.config.presets import load_preset
from sim_core.config.readings import DEFAULT_READING, load_reading
from sim_core.config.scenario import scenario_overrides
from sim_core.config.values import resolve
from sim_core.engine import layout as Lo

GROUPS = (
    "s1-case1",
    "s1-case2",
    "s2",
    "s3",
    "exp1",
    "exp2",
    "exp1-ideal",
    "s3-fine",
    "s2-long",
    "s2-family",
    "s2-family-long",
)
QUICK_DURATION = {
    "s1-case1": 6.0,
    "s1-case2": 6.0,
    "s2": 6.0,
    "s3": 10.0,
    "exp1": 8.0,
    "exp2": 22.0,
    "exp1-ideal": 8.0,
    "s3-fine": 10.0,
    "s2-family": 6.0,
}
"""Seconds simulated per group under ``--quick`` (experiment 2 must pass its push at 20 s); the long groups
run RUN_LENGTH_FACTOR times their base group's."""
S3_FINE_DT = 2e-4  # s: scenario 3 again at this sample time (the presets' is 1 ms)
LONG_GROUPS = {"s2-long": "s2", "s2-family-long": "s2-family"}


# ---------------------------------------------------------------------- plan and run


def plan(
    quick: bool = False,
    reading: str | None = None,
    seed: int | None = None,
    groups: Sequence[str] = GROUPS,
    long: bool = False,
) -> list[RunSpec]:
    """The reproduction's runs, in a fixed order, each keeping its log: each preset (and
    variant) under ``reading`` (None: the default reading) by :mod:`sim_core.config.scenario`'s
    rule, with the run's own values (ideal sensors; ``--quick``'s duration) on top. ``seed``:
    the runs with this noise seed (``sim.seed``, labels "... (seed k)"); ``groups``: only these;
    ``long``: every run at RUN_LENGTH_FACTOR times its length (labels "... (x2 length)")."""
    reading = load_reading(DEFAULT_READING if reading is None else reading).name
    # (group, preset, label, variant, the run's own overrides on the scenario, the values it varies)
    items: list[tuple[str, str, str, int | None, dict[str, Any], dict[str, Any]]] = []
    for group, name in (("s1-case1", "sim-s1-case1"), ("s1-case2", "sim-s1-case2"), ("s2", "sim-s2")):
        for i, v in enumerate(load_preset(name).variants):
            items.append((group, name, f"{name}: {v.label}", i, {}, dict(v.overrides)))
    for name in ("sim-s3-astw", "sim-s3-stw"):
        items.append(("s3", name, name, None, {}, {}))
    for exp in ("exp1", "exp2"):
        for c in EXPERIMENT_CONTROLLERS:
            items.append((exp, f"{exp}-{c}", f"{exp}-{c}", None, {}, {}))
    ideal = {"sensors.mode": "ideal"}
    for c in EXPERIMENT_CONTROLLERS:
        items.append(("exp1-ideal", f"exp1-{c}", f"exp1-{c} (ideal sensors)", None, ideal, ideal))
    items += _robustness_items()
    if seed is not None:
        items = [
            (g, p, f"{lb} (seed {seed})", v, {**o, "sim.seed": seed}, {**vs, "sim.seed": seed})
            for g, p, lb, v, o, vs in items
        ]
    items = [it for it in items if it[0] in groups]
    if long:
        items = [(g, p, f"{lb} ({LONG_LABEL})", v, o, vs) for g, p, lb, v, o, vs in items]
    specs = []
    for i, (group, preset, label, variant, own, values) in enumerate(items):
        base_group = LONG_GROUPS.get(group, group)
        extra = {**own, "sim.duration": QUICK_DURATION[base_group]} if quick else own
        config = scenario_overrides(preset, reading=reading, variant=variant, overrides=extra)
        if long or group in LONG_GROUPS:  # the run's length is then one of the values it varies
            length = {"sim.duration": RUN_LENGTH_FACTOR * float(resolve(config)["sim.duration"])}
            extra, values = {**extra, **length}, {**values, **length}
            config = scenario_overrides(preset, reading=reading, variant=variant, overrides=extra)
        specs.append(RunSpec(i, label, config, values, preset=preset, group=group, keep_log=True, reading=reading))
    return specs


def note(text: str, quiet: bool = False) -> None:
    """One line of the reproduction's progress on stderr (none with ``quiet``)."""
    if not quiet:
        print(f"reproduce: {text}", file=sys.stderr, flush=True)


def seed_claims(
    names: Sequence[str], quick: bool, workers: int | None, lab: dict[str, Results], *, quiet: bool = False
) -> dict[str, list[list[Claim]]]:
    """Per reading, the experiment claims on each seed of :data:`~iwip_lab.studies.claims_seeds.SEEDS`
    (the lab's seed from ``lab``, the others run here one seed at a time, every reading's runs of
    a seed together, the logs dropped once the claims are evaluated: memory stays one seed's runs).
    The ideal-sensor runs (no noise) are the lab's on every seed."""
    out = {r: [experiment_claims(lab[r])] for r in names}
    for seed in EXTRA_SEEDS:
        t0 = time.perf_counter()
        runs = run_readings(names, functools.partial(_seed_plan, quick, seed), workers)
        for r in names:
            res = collect(runs.outcomes[r])
            res.exp1_ideal = lab[r].exp1_ideal
            out[r].append(experiment_claims(res))
        note(f"seed {seed}: {len(runs.unique)} runs in {time.perf_counter() - t0:.1f} s", quiet)
        del runs  # the seed's logs go with it
    return out


def _seed_plan(quick: bool, seed: int, reading: str) -> list[RunSpec]:
    return plan(quick=quick, reading=reading, seed=seed, groups=SEED_GROUPS)


def length_claims(
    names: Sequence[str], quick: bool, workers: int | None, *, quiet: bool = False
) -> dict[str, list[Claim]]:
    """Per reading, every claim on :data:`~iwip_lab.studies.claims_length.LENGTH_GROUPS`' runs at
    RUN_LENGTH_FACTOR times their length (scenario 2's claims "not checked" there), the logs
    dropped once evaluated."""
    t0 = time.perf_counter()
    runs = run_readings(names, functools.partial(_long_plan, quick), workers)
    out = {r: claims_mod.evaluate(collect(runs.outcomes[r])) for r in names}
    note(f"{LONG_LABEL}: {len(runs.unique)} runs in {time.perf_counter() - t0:.1f} s", quiet)
    return out


def _long_plan(quick: bool, reading: str) -> list[RunSpec]:
    return plan(quick=quick, reading=reading, groups=LENGTH_GROUPS, long=True)


def _robustness_items() -> list[tuple[str, str, str, int | None, dict[str, Any], dict[str, Any]]]:
    """The extra runs that test the simulation verdicts: scenario 3 at S3_FINE_DT, scenario 2 at twice
    its length, and scenario 2's 200 % on the family of plants with Remark 7's Theta (both lengths)."""
    items: list[tuple[str, str, str, int | None, dict[str, Any], dict[str, Any]]] = []
    fine = {"sim.dt": S3_FINE_DT}
    for name in ("sim-s3-astw", "sim-s3-stw"):
        items.append(("s3-fine", name, f"{name} (dt = {S3_FINE_DT * 1e3:g} ms)", None, fine, fine))
    for i, v in enumerate(load_preset("sim-s2").variants):
        items.append(("s2-long", "sim-s2", f"sim-s2: {v.label} ({LONG_LABEL})", i, {}, dict(v.overrides)))
    for group, tag in (("s2-family", ""), ("s2-family-long", f" ({LONG_LABEL})")):
        for label, plant in family_plants():
            items.append((group, "sim-s2", f"sim-s2: 200 %, {label}{tag}", None, plant, plant))
    return items


def collect(outcomes: Sequence[RunOutcome]) -> Results:
    """Group outcomes by scenario (variant order; experiments by controller)."""
    by: dict[str, list[RunOutcome]] = {g: [] for g in GROUPS}
    for o in sorted(outcomes, key=lambda o: o.index):
        by[o.group].append(o)
    return Results(
        s1_case1=by["s1-case1"],
        s1_case2=by["s1-case2"],
        s2=by["s2"],
        s3={o.controller: o for o in by["s3"]},
        exp1={o.controller: o for o in by["exp1"]},
        exp2={o.controller: o for o in by["exp2"]},
        exp1_ideal={o.controller: o for o in by["exp1-ideal"]},
        s3_fine={o.controller: o for o in by["s3-fine"]},
        s2_long=by["s2-long"],
        s2_family=by["s2-family"],
        s2_family_long=by["s2-family-long"],
    )


# ---------------------------------------------------------------------- Table 1


def table1(r: Results) -> list[list[Any]]:
    """Rows of Table 1: ISE (rad^2 s) and IAE (rad s) of theta1 over each whole run."""
    rows = []
    for exp_no, exp in ((1, r.exp1), (2, r.exp2)):
        for c in EXPERIMENT_CONTROLLERS:
            o = exp[c]
            rows.append([exp_no, c, o.preset, o.t_end, o.status, o.metrics["ise"], o.metrics["iae"]])
    return rows


# ---------------------------------------------------------------------- figures


def sliding_rate(sigma: np.ndarray, dt: float) -> np.ndarray:
    """d sigma / dt (rad/s) by central differences on the control samples."""
    if sigma.size < 2:
        return np.zeros_like(sigma)
    return np.gradient(sigma, dt)


def trace(o: RunOutcome, label: str, color: str) -> Any:
    """The signals a figure draws from a run's log."""
    from iwip_lab.studies.figures import Trace

    log = o.log if o.log is not None else np.empty((0, Lo.N_L))
    sig = {
        name: log[:, Lo.L[name]]
        for name in ("t", "theta1", "theta1_dot", "theta2_dot", "tau", "sigma", "k1", "k2", "voltage")
    }
    sig["sigma_dot"] = sliding_rate(sig["sigma"], o.dt)
    return Trace(label, color, sig)


def make_figures(r: Results, out: Path, quick: bool) -> list[FigureInfo]:
    """Write the paper's Figures 3-6, 8 and 9 (and the experiments' adapted gains)."""
    from iwip_lab.studies import figures as F

    dpi = 60 if quick else 110
    fig_dir = out / "figures"
    info: list[FigureInfo] = []

    def variants(outs: list[RunOutcome]) -> list[Any]:
        return [trace(o, o.label.split(": ", 1)[-1], f"C{i}") for i, o in enumerate(outs)]

    def ctrl(exp: dict[str, RunOutcome], names: Sequence[str]) -> list[Any]:
        return [trace(exp[c], c.upper(), F.CONTROLLER_COLORS[c]) for c in names if c in exp]

    for key, outs, title in (
        ("fig3", r.s1_case1, "Scenario 1, case 1 (eps = 1e-2, mu = 1e-4, eta = 0.1, km = 0.1): (omega1, gamma1)"),
        ("fig4", r.s1_case2, "Scenario 1, case 2 (omega1 = 105, gamma1 = 57): (mu, eps)"),
        ("fig5", r.s2, "Scenario 2: additive uncertainty on I and m0"),
    ):
        if outs:
            F.astw_states_figure(variants(outs), title, fig_dir / f"{key}.png", dpi)
            info.append(FigureInfo(key, f"figures/{key}.png", f"{title} (paper's Figure {key[3:]})"))
    if r.s3:
        t_end = max(o.t_end for o in r.s3.values())
        zoom = (max(0.0, t_end - (t_end / 3 if quick else 10.0)), t_end)
        title = "Scenario 3: D(z2, t) on the wheel, ASTW vs STW (k1 = 195, k2 = 2.43)"
        F.disturbance_figure(ctrl(r.s3, ("stw", "astw")), title, fig_dir / "fig6.png", zoom, dpi)
        info.append(
            FigureInfo(
                "fig6", "figures/fig6.png", f"{title}; right: zoom on [{zoom[0]:g}, {zoom[1]:g}] s (paper's Figure 6)"
            )
        )
    if r.exp1:
        t_end = max(o.t_end for o in r.exp1.values())
        vz = (t_end / 2, t_end / 2 + 0.5)
        title = "Experiment 1 (testbed model), nominal: SMC, STW, RISE, ASTW"
        F.experiment1_figure(ctrl(r.exp1, EXPERIMENT_CONTROLLERS), title, fig_dir / "fig8.png", vz, dpi)
        info.append(
            FigureInfo(
                "fig8", "figures/fig8.png", f"{title}; (f) zoomed on [{vz[0]:g}, {vz[1]:g}] s (paper's Figure 8)"
            )
        )
    if r.exp2:
        any_run = next(iter(r.exp2.values()))
        t_push = float(any_run.config["push.t"])
        t_end = max(o.t_end for o in r.exp2.values())
        window = (max(0.0, t_push - 1.0), min(t_end, t_push + 3.0)) if math.isfinite(t_push) else (0.0, t_end)
        title = f"Experiment 2 (testbed model): push at t = {t_push:g} s"
        F.experiment2_figure(ctrl(r.exp2, EXPERIMENT_CONTROLLERS), title, fig_dir / "fig9.png", window, dpi)
        info.append(
            FigureInfo(
                "fig9", "figures/fig9.png", f"{title}, zoom on [{window[0]:g}, {window[1]:g}] s (paper's Figure 9)"
            )
        )
    rows = [
        (name, ctrl(exp, ("smc", "astw"))) for name, exp in (("experiment 1", r.exp1), ("experiment 2", r.exp2)) if exp
    ]
    if rows:
        F.gains_figure(
            rows, "Experiments: adapted gains (SMC: K in k1; ASTW: k1, k2 = 2 eps k1)", fig_dir / "gains.png", dpi
        )
        info.append(
            FigureInfo("gains", "figures/gains.png", "Adapted gains in the experiments (not a figure of the paper)")
        )
    return info


def _git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty"],  # "-dirty": the work tree differs from the commit
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None


def main(args: Any) -> int:
    """``iwip-lab reproduce``; ``args`` from the CLI parser (out, quick, workers, reading, readings, quiet)."""
    from iwip_lab.cli.readings import checked_reading, parse_readings

    primary = checked_reading(getattr(args, "reading", None))
    names = parse_readings(args.readings) if getattr(args, "readings", None) else [primary]
    if primary not in names:
        if getattr(args, "reading", None) is not None:
            raise ConfigError("--reading", f"{primary!r} is not among --readings {','.join(names)}")
        primary = names[0]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    workers = args.workers or None
    quiet = bool(getattr(args, "quiet", False))
    n_plan = len(plan(quick=args.quick, reading=primary))
    note(
        f"{n_plan} runs{' (quick)' if args.quick else ''}"
        + (f" under each of {len(names)} readings" if len(names) > 1 else f", reading {primary}"),
        quiet,
    )
    t0 = time.perf_counter()
    bar = RunProgress("reproduce", quiet=quiet)
    runs = run_readings(names, lambda r: plan(quick=args.quick, reading=r), workers, bar)
    by_reading = {r: collect(runs.outcomes[r]) for r in names}
    per_seed = seed_claims(names, args.quick, workers, by_reading, quiet=quiet)
    long_by = length_claims(names, args.quick, workers, quiet=quiet)
    region = remark1.acrobot_region(7 if args.quick else remark1.ROA_Q1.size)
    r1_claims = remark1.claims(region)  # the systems' standalone loop: the same under every reading
    claims_by = {
        r: merge_seeds(with_length(claims_mod.evaluate(by_reading[r]), long_by[r]), per_seed[r]) + r1_claims
        for r in names
    }
    outcomes = runs.outcomes[primary]
    results = collect(outcomes)
    claims = claims_by[primary]
    table = table1(results)
    note("figures", quiet)
    figs = make_figures(results, out, args.quick)
    figs.append(remark1.region_figure(region, out))
    command = "iwip-lab reproduce --out " + str(args.out) + (" --quick" if args.quick else "")
    if getattr(args, "reading", None) is not None:
        command += f" --reading {primary}"
    if len(names) > 1:
        command += f" --readings {args.readings}"
    meta = {
        "command": command,
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": _git_commit(),
        "runs": len(runs.unique),
        "workers": workers or default_workers(),
        "quick": bool(args.quick),
        "wall": time.perf_counter() - t0,
        "reading": primary,
    }
    write_outputs(
        out,
        outcomes,
        claims,
        table,
        figs,
        meta,
        claims_doc=claims_json(primary, claims_by),
        extra=matrix_blocks(primary, claims_by, runs),
        scenarios=scenario_blocks(results),
    )
    if len(names) > 1:
        write_table_csv(out / "matrix_runs.csv", MATRIX_RUNS_HEADER, matrix_runs_rows(runs))
    wall = time.perf_counter() - t0
    for i, c in enumerate(claims):
        per = "  ".join(f"{r}: {claims_by[r][i].verdict}" for r in names) if len(names) > 1 else c.verdict
        print(f"  {c.statement}: {per}")
    print(
        f"reproduce: {len(runs.unique)} runs ({runs.planned} planned) in {wall:.1f} s; "
        f"report: {out / 'report.md'} and {out / 'report.html'}"
    )
    return 0
