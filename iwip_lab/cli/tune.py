"""``iwip-lab tune``: the paper's 8-step tuning algorithm carried out on headless runs.

Writes the tuned preset (TOML, loadable with ``sim_core.config.presets.load_preset``), the report
as Markdown and the same report as JSON (next to the Markdown, ``.json``), and shows a
progress line on stderr while it works. Exit status 0 if the behaviour is satisfactory
(step 8 met), 1 if not (the files are written all the same), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, TextIO

from iwip_lab.cli.readings import add_reading_argument, checked_reading
from sim_core.tuning.autotune import BUDGETS, Progress, autotune


def add_parser(sub: argparse._SubParsersAction[Any]) -> argparse.ArgumentParser:
    """Register ``tune`` on the CLI's subparsers."""
    tp = sub.add_parser("tune", help="tune the ASTW by the paper's 8-step algorithm on headless runs")
    tp.add_argument("--preset", required=True, help="the scenario to tune on (e.g. exp2-astw)")
    tp.add_argument("--out", default="tuned.toml", help="tuned preset (default tuned.toml)")
    tp.add_argument(
        "--report",
        default=None,
        help="report, Markdown; the JSON goes next to it (default: tune-report.md in --out's folder)",
    )
    tp.add_argument("--seed", type=int, default=0, help="first noise seed of the tries (default 0)")
    tp.add_argument("--budget", choices=sorted(BUDGETS), default="full", help="quick or full (default full)")
    tp.add_argument("--no-compare", action="store_true", help="skip the comparison with the preset's own gains")
    add_reading_argument(tp)
    return tp


class ProgressLine:
    """Prints the tuner's progress to ``stream``: one rewritten line on a terminal, else
    one line per try (a log)."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.tty = stream.isatty()

    def __call__(self, p: Progress) -> None:
        text = f"[{100 * p.fraction:3.0f} %] try {p.tries}: {p.message}"
        if self.tty:
            self.stream.write("\r\033[K" + text + ("\n" if p.label == "done" else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def report_path(out: str) -> Path:
    """The default report: ``tune-report.md`` next to the tuned preset ``out`` (never the cwd)."""
    return Path(out).parent / "tune-report.md"


def main(args: argparse.Namespace) -> int:
    """Run ``iwip-lab tune``; returns the exit status."""
    reading = checked_reading(args.reading)
    result = autotune(
        args.preset,
        seed=args.seed,
        budget=args.budget,
        progress=ProgressLine(sys.stderr),
        compare=not args.no_compare,
        reading=reading,
    )
    report = Path(args.report) if args.report is not None else report_path(args.out)
    report_json = report.with_suffix(".json")
    Path(args.out).write_text(result.preset_toml())
    report.write_text(result.report_markdown())
    report_json.write_text(result.report_json())
    verdict = "satisfactory" if result.satisfactory else "NOT satisfactory"
    print(f"tuned preset {args.preset} (reading {reading}, seed {args.seed}, budget {args.budget}): {verdict}")
    for key, value in result.tuned.items():
        print(f"  {key:28s} {value!r:>12}   (preset: {result.state.base.get(key)!r})")
    if result.comparison:
        print("  " + result.comparison["summary"])
    print(f"  wrote {args.out}, {report}, {report_json}")
    return 0 if result.satisfactory else 1
