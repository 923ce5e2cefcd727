"""``iwip-lab reproduce``: the paper's scenarios, figures, Table 1 and claims in one command.

Runs (from the presets, through :func:`iwip_lab.studies.sweep.run_batch`'s process pool):

- scenario 1 case 1: the variants of ``sim-s1-case1`` ((omega1, gamma1) pairs), Fig. 3;
- scenario 1 case 2: the variants of ``sim-s1-case2`` ((mu, eps) pairs), Fig. 4;
- scenario 2: the variants of ``sim-s2`` (uncertainty on I and m0), Fig. 5;
- scenario 3: ``sim-s3-astw`` and ``sim-s3-stw`` under D(z2, t), Fig. 6;
- experiment 1: ``exp1-{smc,stw,rise,astw}`` on the testbed model, Fig. 8;
- experiment 2: ``exp2-*``, the same with the push at 20 s, Fig. 9;
- experiment 1 again with ideal sensors (the chattering claim tells switching from noise).

Writes to ``--out``: ``report.md`` and ``report.html`` (the claims with their verdicts,
criteria and numbers, Table 1, the figures, every run), ``table1.csv`` and ``table1.md``
(ISE in rad^2 s and IAE in rad s of each controller in both experiments), ``claims.json``,
``runs.csv`` and ``figures/*.png``. ``--quick`` shortens the runs (for tests).
"""

from __future__ import annotations

import datetime
import html
import json
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from iwip_lab.studies import claims as claims_mod
from iwip_lab.studies.claim_criteria import Claim, Results
from iwip_lab.studies.sweep import METRIC_KEYS, RunOutcome, RunSpec, csv_cell, progress_printer, write_table_csv
from sim_core import ConfigError
from sim_core.config.presets import load_preset
from sim_core.config.readings import DEFAULT_READING, load_reading
from sim_core.config.scenario import scenario_overrides
from sim_core.engine import layout as Lo

EXPERIMENT_CONTROLLERS = ("smc", "stw", "rise", "astw")
GROUPS = ("s1-case1", "s1-case2", "s2", "s3", "exp1", "exp2", "exp1-ideal")
QUICK_DURATION = {"s1-case1": 6.0, "s1-case2": 6.0, "s2": 6.0, "s3": 10.0, "exp1": 8.0, "exp2": 22.0, "exp1-ideal": 8.0}
"""Seconds simulated per group under ``--quick`` (experiment 2 must pass its push at 20 s)."""


# ---------------------------------------------------------------------- plan and run


def plan(quick: bool = False, reading: str | None = None) -> list[RunSpec]:
    """The reproduction's runs, in a fixed order, each keeping its log: each preset (and
    variant) under ``reading`` (None: the default reading) by :mod:`sim_core.config.scenario`'s
    rule, with the run's own values (ideal sensors; ``--quick``'s duration) on top."""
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
    specs = []
    for i, (group, preset, label, variant, own, values) in enumerate(items):
        extra = {**own, "sim.duration": QUICK_DURATION[group]} if quick else own
        config = scenario_overrides(preset, reading=reading, variant=variant, overrides=extra)
        specs.append(RunSpec(i, label, config, values, preset=preset, group=group, keep_log=True, reading=reading))
    return specs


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
    )


# ---------------------------------------------------------------------- Table 1


TABLE1_HEADER = ("experiment", "controller", "preset", "t_end", "status", "ise", "iae")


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


@dataclass(frozen=True)
class FigureInfo:
    """A written figure: its key, file (relative to the report) and caption."""

    key: str
    path: str
    caption: str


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


# ---------------------------------------------------------------------- report model


@dataclass(frozen=True)
class Link:
    """An inline link."""

    text: str
    href: str


@dataclass(frozen=True)
class Code:
    """Inline code."""

    text: str


@dataclass(frozen=True)
class Strong:
    """Bold text; ``cls`` is the HTML class (verdict colours)."""

    text: str
    cls: str = ""


Inline = str | Link | Code | Strong
Cell = Inline | list[Inline]


@dataclass(frozen=True)
class Heading:
    """A heading of ``level`` 1-3."""

    level: int
    text: str


@dataclass(frozen=True)
class Para:
    """A paragraph."""

    parts: list[Inline]


@dataclass(frozen=True)
class Bullets:
    """A bullet list; each item is a list of inlines."""

    items: list[list[Inline]]


@dataclass(frozen=True)
class Table:
    """A table of inline cells."""

    header: list[str]
    rows: list[list[Cell]]


@dataclass(frozen=True)
class Image:
    """A figure with its caption."""

    src: str
    caption: str


Block = Heading | Para | Bullets | Table | Image


def _parts(cell: Cell) -> list[Inline]:
    return cell if isinstance(cell, list) else [cell]


def _md_inline(parts: Sequence[Inline]) -> str:
    out = []
    for p in parts:
        if isinstance(p, Link):
            out.append(f"[{p.text}]({p.href})")
        elif isinstance(p, Code):
            out.append(f"`{p.text}`")
        elif isinstance(p, Strong):
            out.append(f"**{p.text}**")
        else:
            out.append(p)
    return "".join(out)


def to_markdown(blocks: Sequence[Block]) -> str:
    """The report as Markdown."""
    lines: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            lines += ["#" * b.level + " " + b.text, ""]
        elif isinstance(b, Para):
            lines += [_md_inline(b.parts), ""]
        elif isinstance(b, Bullets):
            lines += [f"- {_md_inline(item)}" for item in b.items] + [""]
        elif isinstance(b, Table):
            lines.append("| " + " | ".join(b.header) + " |")
            lines.append("| " + " | ".join("---" for _ in b.header) + " |")
            for row in b.rows:
                lines.append("| " + " | ".join(_md_inline(_parts(c)).replace("|", "\\|") for c in row) + " |")
            lines.append("")
        elif isinstance(b, Image):
            lines += [f"![{b.caption}]({b.src})", "", f"*{b.caption}*", ""]
    return "\n".join(lines)


def _html_inline(parts: Sequence[Inline]) -> str:
    out = []
    for p in parts:
        if isinstance(p, Link):
            out.append(f'<a href="{html.escape(p.href)}">{html.escape(p.text)}</a>')
        elif isinstance(p, Code):
            out.append(f"<code>{html.escape(p.text)}</code>")
        elif isinstance(p, Strong):
            cls = f' class="{html.escape(p.cls)}"' if p.cls else ""
            out.append(f"<strong{cls}>{html.escape(p.text)}</strong>")
        else:
            out.append(html.escape(p))
    return "".join(out)


CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; line-height: 1.45; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
img { max-width: 100%; border: 1px solid #ddd; }
figure { margin: 1.5em 0; }
figcaption { font-style: italic; color: #444; }
.reproduced { color: #116611; } .partly { color: #aa6600; } .not-reproduced { color: #b00020; } .not-checked { color: #666; }
code { background: #f5f5f5; padding: 0 0.2em; }
"""


def to_html(blocks: Sequence[Block], title: str) -> str:
    """The report as a standalone HTML page (figures linked, not embedded)."""
    body: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            body.append(f"<h{b.level}>{html.escape(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            body.append(f"<p>{_html_inline(b.parts)}</p>")
        elif isinstance(b, Bullets):
            body.append("<ul>" + "".join(f"<li>{_html_inline(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{html.escape(h)}</th>" for h in b.header)
            rows = "".join(
                "<tr>" + "".join(f"<td>{_html_inline(_parts(c))}</td>" for c in row) + "</tr>" for row in b.rows
            )
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif isinstance(b, Image):
            src = html.escape(b.src)
            body.append(
                f'<figure><a href="{src}"><img src="{src}" alt="{html.escape(b.caption)}"></a>'
                f"<figcaption>{html.escape(b.caption)}</figcaption></figure>"
            )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )


def _reading_note(meta: dict[str, Any]) -> list[Inline]:
    if not meta.get("reading"):
        return []
    return [f" Reading: {meta['reading']} (see ", Code("iwip-lab readings"), ")."]


def _verdict(v: str) -> Strong:
    return Strong(v, v.replace(" ", "-"))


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


def _fmt(x: Any) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return "inf" if math.isinf(x) else f"{x:.4g}"
    return str(x)


TITLE = "IWIP Lab: reproduction of the ASTW paper (Hfaiedh, Chemori, Abdelkrim)"


def report_blocks(
    claims: Sequence[Claim],
    table: Sequence[Sequence[Any]],
    figs: Sequence[FigureInfo],
    outcomes: Sequence[RunOutcome],
    meta: dict[str, Any],
    extra: Sequence[Block] = (),
) -> list[Block]:
    """The report's content, rendered by :func:`to_markdown` and :func:`to_html`; ``extra``
    (the readings matrix) follows the summary table."""
    counts = {v: sum(c.verdict == v for c in claims) for v in ("reproduced", "partly", "not reproduced", "not checked")}
    fig_by_key = {f.key: f for f in figs}
    blocks: list[Block] = [
        Heading(1, TITLE),
        Para(
            [
                "Generated by ",
                Code(meta["command"]),
                f" on {meta['date']}"
                + (f" at commit {meta['commit']}" if meta.get("commit") else "")
                + f": {meta['runs']} runs, "
                f"{meta['wall']:.1f} s wall time on {meta['workers']} process(es)."
                + (" Quick mode: shortened runs, so verdicts may differ from the full run." if meta["quick"] else ""),
                *_reading_note(meta),
            ]
        ),
        Para(
            [
                "The simulations run this lab's models of the paper's plant (its simulation plant is not published; "
                "see the README's assumptions and each preset's sources); the experiments run a model of the testbed "
                "(DC motor, encoder, noisy inclinometer, 6 ms sampling), not the testbed. Each claim's verdict is computed "
                "from the numbers shown, by the criterion stated: reproduced (every condition holds), partly (some), "
                "not reproduced (none)."
            ]
        ),
        Heading(2, "Summary"),
        Para(
            [
                f"{len(claims)} claims: {counts['reproduced']} reproduced, {counts['partly']} partly, "
                f"{counts['not reproduced']} not reproduced"
                + (f", {counts['not checked']} not checked" if counts["not checked"] else "")
                + "."
            ]
        ),
        Table(
            ["#", "claim (paper)", "where", "verdict", "numbers"],
            [[str(i + 1), c.statement, c.source, _verdict(c.verdict), c.evidence] for i, c in enumerate(claims)],
        ),
        *extra,
        Heading(2, "Claims in detail"),
    ]
    for i, c in enumerate(claims):
        links: list[Inline] = []
        for key in c.figures:
            target = fig_by_key.get(key)
            if target is not None:
                links += [Link(key, target.path), " "]
            elif key == "table1":
                links += [Link("Table 1", "table1.md"), " "]
        blocks += [
            Heading(3, f"{i + 1}. {c.statement}"),
            Bullets(
                [
                    ["where in the paper: ", c.source],
                    ["criterion: ", c.criterion],
                    ["verdict: ", _verdict(c.verdict)],
                    ["numbers: ", c.evidence],
                    *([["see: ", *links]] if links else []),
                ]
            ),
        ]
    blocks += [
        Heading(2, "Table 1: ISE and IAE of theta1 in the experiments"),
        Para(
            [
                "ISE (51) in rad^2 s and IAE (52) in rad s over each whole run, lowest of each column in bold. Files: ",
                Link("table1.csv", "table1.csv"),
                ", ",
                Link("table1.md", "table1.md"),
                ".",
            ]
        ),
        table1_markdown_table(table),
        Heading(2, "Figures"),
    ]
    blocks += [Image(f.path, f.caption) for f in figs]
    blocks += [
        Heading(2, "Every run"),
        Para(
            [
                "Metrics of every run (all of them, machine-readable, in ",
                Link("runs.csv", "runs.csv"),
                "; claims in ",
                Link("claims.json", "claims.json"),
                "). stable = not diverged and |theta1| < 0.05 rad over the last 2 s; settling = |theta1| < 0.01 rad from then on, for at least 1 s (else none).",
            ]
        ),
        Table(
            ["run", "preset", "controller", "status", "t_end (s)", "ISE", "IAE", "settling (s)", "peak k1", "stable"],
            [
                [
                    o.label,
                    Code(o.preset or ""),
                    o.controller,
                    o.status,
                    _fmt(o.t_end),
                    _fmt(o.metrics["ise"]),
                    _fmt(o.metrics["iae"]),
                    _fmt(o.metrics["settling_time"]),
                    _fmt(o.metrics["peak_k1"]),
                    "yes" if o.stable else "no",
                ]
                for o in outcomes
            ],
        ),
    ]
    return blocks


def table1_markdown_table(table: Sequence[Sequence[Any]]) -> Table:
    """Table 1 pivoted: a row per controller, ISE and IAE per experiment (lowest in bold)."""
    cols = [(1, "ise"), (1, "iae"), (2, "ise"), (2, "iae")]
    value = {(int(r[0]), str(r[1]), m): float(r[5 if m == "ise" else 6]) for r in table for m in ("ise", "iae")}
    best = {col: min(value[(col[0], c, col[1])] for c in EXPERIMENT_CONTROLLERS) for col in cols}
    rows: list[list[Cell]] = []
    for c in EXPERIMENT_CONTROLLERS:
        row: list[Cell] = [c.upper()]
        for col in cols:
            v = value[(col[0], c, col[1])]
            row.append(Strong(f"{v:.4g}") if v == best[col] else f"{v:.4g}")
        rows.append(row)
    return Table(["controller", "exp. 1 ISE", "exp. 1 IAE", "exp. 2 ISE", "exp. 2 IAE"], rows)


# ---------------------------------------------------------------------- command


RUNS_HEADER = (
    "run",
    "group",
    "preset",
    "label",
    "controller",
    "status",
    "success",
    "tail_max_abs_theta1",
    *METRIC_KEYS,
    "message",
)


def write_outputs(
    out: Path,
    outcomes: Sequence[RunOutcome],
    claims: Sequence[Claim],
    table: Sequence[Sequence[Any]],
    figs: Sequence[FigureInfo],
    meta: dict[str, Any],
    claims_doc: list[dict[str, Any]] | None = None,
    extra: Sequence[Block] = (),
) -> None:
    """Write the report, Table 1, claims.json and runs.csv into ``out``; ``claims_doc``
    replaces the claims' own JSON (the readings matrix), ``extra`` blocks follow the summary."""
    write_table_csv(out / "table1.csv", TABLE1_HEADER, table)
    t1 = table1_markdown_table(table)
    (out / "table1.md").write_text(
        to_markdown([Heading(1, "Table 1: ISE (rad^2 s) and IAE (rad s) of theta1"), t1])
        + "\nExact values: table1.csv.\n"
    )
    write_table_csv(
        out / "runs.csv",
        RUNS_HEADER,
        [
            [o.index, o.group, o.preset, o.label, o.controller, o.status, int(o.stable), o.tail_max_abs_theta1]
            + [o.metrics.get(k) for k in METRIC_KEYS]
            + [o.message]
            for o in outcomes
        ],
    )
    doc = claims_doc if claims_doc is not None else [c.to_json() for c in claims]
    (out / "claims.json").write_text(json.dumps(doc, indent=2, default=csv_cell) + "\n")
    blocks = report_blocks(claims, table, figs, outcomes, meta, extra)
    (out / "report.md").write_text(to_markdown(blocks))
    (out / "report.html").write_text(to_html(blocks, TITLE))


def main(args: Any) -> int:
    """``iwip-lab reproduce``; ``args`` from the CLI parser (out, quick, workers, reading, readings)."""
    from iwip_lab.cli.readings import checked_reading, parse_readings
    from iwip_lab.studies.readings_matrix import (
        MATRIX_RUNS_HEADER,
        claims_json,
        matrix_blocks,
        matrix_runs_rows,
        run_readings,
    )
    from iwip_lab.studies.sweep import default_workers

    primary = checked_reading(getattr(args, "reading", None))
    names = parse_readings(args.readings) if getattr(args, "readings", None) else [primary]
    if primary not in names:
        if getattr(args, "reading", None) is not None:
            raise ConfigError("--reading", f"{primary!r} is not among --readings {','.join(names)}")
        primary = names[0]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    workers = args.workers or None
    n_plan = len(plan(quick=args.quick, reading=primary))
    print(
        f"reproduce: {n_plan} runs{' (quick)' if args.quick else ''}"
        + (f" under each of {len(names)} readings" if len(names) > 1 else f", reading {primary}"),
        file=sys.stderr,
        flush=True,
    )
    t0 = time.perf_counter()
    runs = run_readings(names, lambda r: plan(quick=args.quick, reading=r), workers, progress_printer(every=1))
    claims_by = {r: claims_mod.evaluate(collect(runs.outcomes[r])) for r in names}
    outcomes = runs.outcomes[primary]
    results = collect(outcomes)
    claims = claims_by[primary]
    table = table1(results)
    print("reproduce: figures", file=sys.stderr, flush=True)
    figs = make_figures(results, out, args.quick)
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
