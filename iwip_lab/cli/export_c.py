"""``iwip-lab export-c``: the configured controller as a verified, portable C99 module."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from iwip_lab.cli.readings import add_reading_argument
from iwip_lab.cli.simulate import build_simulation
from sim_core.codegen import CodegenError
from sim_core.codegen.cmodule import EXPORTABLE
from sim_core.codegen.export import ExportError, export
from sim_core.codegen.templates import float_seeds_text, tail_text


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``export-c`` on the CLI's subparsers."""
    ep = sub.add_parser(
        "export-c",
        help="export the configured controller as C99 (module, test vectors, sketch) and verify it",
    )
    ep.add_argument("--preset", required=True, help="preset name (see `iwip-lab presets`)")
    add_reading_argument(ep)
    ep.add_argument("--controller", help="override the preset's controller (stw, astw, smc, rise, lqr)")
    ep.add_argument("--variant", type=int, help="apply the preset's variant number N (0-based)")
    ep.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a configuration key (repeatable)")
    ep.add_argument("--duration", type=float, help="seconds of test vectors (default: the preset's sim.duration)")
    ep.add_argument("--out", required=True, help="output folder (created; existing files of the export replaced)")
    ep.add_argument("--real", choices=("double", "float"), default="double", help="the C real type (default double)")
    ep.add_argument("--json", action="store_true", help="print the verification report as JSON")
    ep.set_defaults(func=cmd_export_c, config=None)
    return ep


def source_lines(args: argparse.Namespace, preset: str | None, reading: str | None) -> tuple[str, ...]:
    """Where the numbers come from, for the header comment: preset, reading, variant, overrides."""
    lines = [f"Configuration: preset {preset}, reading {reading}"]
    if args.variant is not None:
        lines.append(f"variant {args.variant}")
    if args.controller:
        lines.append(f"controller {args.controller}")
    for item in args.set or []:
        lines.append(f"--set {item}")
    return (", ".join(lines) + ".",)


def cmd_export_c(args: argparse.Namespace) -> int:
    """Write and verify the export; 0 if it reproduces the kernel, 1 if not."""
    if args.duration is not None and not args.duration > 0:
        print("error: --duration: must be > 0 s", file=sys.stderr)
        return 2
    sim = build_simulation(args)  # --duration becomes sim.duration, the vectors' length
    name = sim.config["controller.name"]
    if name not in EXPORTABLE:
        print(
            f"error: controller.name: {name!r} has no C export (exportable: {', '.join(EXPORTABLE)})", file=sys.stderr
        )
        return 2
    out = Path(args.out)
    try:
        report = export(sim.config, out, real=args.real, source_lines=source_lines(args, sim.preset, sim.reading))
    except ExportError as exc:
        print(f"export-c: FAILED: {exc} (files in {out}, report in {out / 'export_report.json'})", file=sys.stderr)
        return 1
    except CodegenError as exc:
        print(f"export-c: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: --out {out}: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(print_report(report, out))
    return 0


def print_report(report: dict[str, Any], out: Path) -> str:
    """The human summary of a verification report."""
    on = "" if report.get("system", "iwip") == "iwip" else f" on the {report['system']}"
    lines = [
        f"wrote {out}/iwip_controller.h, .c, test_vectors.csv ({report['steps']} steps), check_vectors.c, "
        "iwip_example.ino, README.md",
        f"  {report['controller']}{on} ({report['real']}), command = {report['command']}",
        f"  largest difference from the kernel: {report['max_rel_error']:.3g} relative, "
        f"{report['max_abs_error']:.3g} absolute"
        + (f" (allowed {report['tolerance']:g}): verified" if report["tolerance"] else ""),
        f"  state {report['state_bytes']} B, struct {report['struct_bytes']} B, "
        f"object code {report['object_code_bytes']} B, {report['ns_per_step']} ns per step",
    ]
    if "float_run" in report:
        f = report["float_run"]
        k = report["kernel_run"]
        lines.append(
            f"  closed loop with the float build: {f['status']}, {tail_text(f, k)}: criteria "
            + ("met" if f["meets_criteria"] else "NOT met")
        )
        fm, km = f["metrics"], k["metrics"]
        lines.append(
            f"  ISE {fm.get('ise'):.4g} (kernel {km.get('ise'):.4g}), IAE {fm.get('iae'):.4g} (kernel {km.get('iae'):.4g})"
        )
        lines.append("  " + float_seeds_text(report["float_seeds"]))
    return "\n".join(lines)
