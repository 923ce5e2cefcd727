"""``iwip-lab``: the lab's command line.

    iwip-lab simulate --preset NAME [--controller NAME] [--duration S] [--set KEY=VALUE ...]
                      [--variant N] [--out run.csv] [--json] [--print-config]
                      [--config run-config.json] [--replay run.json]
    iwip-lab presets [--json]          list the presets
    iwip-lab readings [--json]         list the readings of the paper (--reading NAME on simulate,
                                       sweep, tune, reproduce; reproduce --readings all|a,b: the matrix)
    iwip-lab controllers [--json]      list the controllers and their parameter schemas
    iwip-lab systems [--json]          list the Class-I systems (iwip, tora, acrobot), name first
    iwip-lab params [--json]           list every configuration key
    iwip-lab tune --preset NAME [--out tuned.toml] [--report tune-report.md] [--seed S] [--budget quick|full]
                                       the paper's 8-step tuning algorithm on headless runs
    iwip-lab reproduce --out DIR [--quick] [--workers N]   the paper's scenarios, figures, Table 1, claims
    iwip-lab sweep --preset NAME [--controller A,B] (--grid KEY=v1,v2 ... | --monte-carlo N --uniform KEY=lo,hi ...)
                   [--seed S] [--set KEY=VALUE] --out DIR [--workers N] [--scheduler ADDRESS] [--no-plots]
    iwip-lab readme-claims --claims DIR/claims.json [--write] [--readme README.md]
                                       the README's claims table from a reproduce report
    iwip-lab export-c --preset NAME [--reading R] [--set KEY=VALUE ...] --out DIR [--real double|float]
                                       the controller as verified C99 (module, test vectors, sketch)
    iwip-lab serve [--host H] [--port P] [--token T]   the browser lab (one process; several: docs/deployment.md)
    iwip-lab analyze --preset NAME [--reading R] [--set KEY=VALUE ...] [--json] [--no-verify]
                                       verdict; eigenvalues, zero dynamics, inertia margin, sampled poles;
                                       reaching, sampled chattering band, a 5 s verification run

Benchmarks: ``./lab bench NAME`` (``bench/``, not part of the wheel).

Bad input exits with status 2 and a message naming the offending key.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any, cast

from iwip_lab.cli import checks, simulate
from iwip_lab.cli.checks import CliError, OneLineParser
from iwip_lab.cli.readings import add_reading_argument, cmd_readings
from sim_core import CONTROLLERS, REGISTRY, ConfigError
from sim_core.config.presets import PresetError, list_presets, load_preset

build_simulation = simulate.build_simulation
"""Re-exported: :func:`iwip_lab.cli.simulate.build_simulation`."""

__all__ = ["CliError", "build_simulation", "main", "make_parser"]


def cmd_presets(args: argparse.Namespace) -> int:
    """List the presets."""
    items = [load_preset(n).summary() for n in list_presets()]
    if args.json:
        print(json.dumps(items, indent=2))
    else:
        for it in items:
            print(f"{it['name']:20s} {it['controller']:5s} {it['title']}")
    return 0


def cmd_controllers(args: argparse.Namespace) -> int:
    """List the controllers with their parameter schemas."""
    items = [c.schema_json() for c in CONTROLLERS.values()]
    if args.json:
        print(json.dumps(items, indent=2))
    else:
        for c in CONTROLLERS.values():
            print(f"{c.name:5s} {c.title}: {c.description}")
            for s in c.specs:
                steps = f" [tuning steps {','.join(map(str, s.tuning_steps))}]" if s.tuning_steps else ""
                print(f"      {s.key:32s} {s.symbol:8s} default {s.default!s:10s} {s.unit}{steps}")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    """List every configuration key."""
    if args.json:
        print(json.dumps([s.to_json() for s in REGISTRY.specs.values()], indent=2))
    else:
        for s in REGISTRY.specs.values():
            rng = (
                f"[{s.minimum}, {s.maximum}]"
                if s.kind in ("float", "int")
                else (str(list(s.choices)) if s.choices else "")
            )
            print(f"{s.key:34s} {s.kind:6s} default {s.default!s:12s} {s.unit:10s} {rng}  {s.description}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """Tune the ASTW by the paper's 8-step algorithm."""
    from iwip_lab.cli import tune

    checks.writable(args.out, "--out")
    if args.report is not None:
        checks.writable(args.report, "--report")
    load_preset(args.preset)  # an unknown preset: one line, before any work
    return tune.main(args)


def cmd_analyze(args: argparse.Namespace) -> int:
    """Stability analysis about the upright."""
    from iwip_lab.cli import analyze

    return analyze.main(args, simulate.parse_sets)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Reproduce the paper: scenarios, figures, Table 1, claims."""
    from iwip_lab.studies import reproduce

    checks.writable_dir(args.out, "--out")
    checks.positive(args.workers, "--workers", maximum=1024)
    return reproduce.main(args)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Grid or Monte Carlo study over configuration keys."""
    from iwip_lab.studies import sweep

    checks.writable_dir(args.out, "--out")
    checks.positive(args.workers, "--workers", maximum=1024)
    return sweep.main(args)


def cmd_readme_claims(args: argparse.Namespace) -> int:
    """The README's claims table from a report's claims.json."""
    from iwip_lab.cli import readme_claims

    try:
        return readme_claims.main(args)
    except readme_claims.ClaimsFileError as exc:
        raise CliError(str(exc)) from None


def cmd_serve(args: argparse.Namespace) -> int:
    """Start the browser lab."""
    if not 0 <= args.port <= 65535:
        raise CliError(f"--port {args.port}: expected 0-65535")
    if not args.host.strip():
        raise CliError("--host: empty")
    try:
        from pydantic import ValidationError

        from server.main import serve
        from server.settings import Settings
    except ImportError as exc:  # the server extra is not installed
        raise CliError(f"the server is not available: {exc}") from None
    try:
        Settings()
    except ValidationError as exc:
        err = exc.errors()[0]
        where = f"IWIP_{str(err['loc'][0]).upper()}" if err["loc"] else "IWIP_* settings"
        raise CliError(f"{where}: {err['msg']}") from None
    return serve(host=args.host, port=args.port, token=args.token, open_browser=False)


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``iwip-lab``."""
    ap = OneLineParser(prog="iwip-lab", description="IWIP Lab: robust control of the inertia wheel inverted pendulum")
    sub = ap.add_subparsers(dest="command", required=True)

    simulate.add_parser(sub).set_defaults(func=simulate.cmd_simulate)

    for name, func, text in (
        ("presets", cmd_presets, "list the presets"),
        ("controllers", cmd_controllers, "list controllers and schemas"),
        ("params", cmd_params, "list every configuration key"),
        ("readings", cmd_readings, "list the readings of the paper (named sets of overrides)"),
    ):
        p = sub.add_parser(name, help=text)
        p.add_argument("--json", action="store_true")
        p.set_defaults(func=func)

    from iwip_lab.cli import tune

    tune.add_parser(sub).set_defaults(func=cmd_tune)
    from iwip_lab.cli import analyze

    analyze.add_parser(sub).set_defaults(func=cmd_analyze)

    from iwip_lab.cli import export_c

    export_c.add_parser(sub)

    rp = sub.add_parser("reproduce", help="the paper's scenarios, figures, Table 1 and claims, with a report")
    rp.add_argument("--out", required=True, help="output folder")
    rp.add_argument("--quick", action="store_true", help="fewer and shorter runs")
    rp.add_argument("--workers", type=int, default=None, help="worker processes (default: all local cores)")
    add_reading_argument(rp)
    rp.add_argument(
        "--readings",
        default=None,
        metavar="all|A,B",
        help="evaluate every claim under each of these readings: the claim x reading matrix",
    )
    rp.add_argument("--quiet", action="store_true", help="no progress on stderr (none either when not a terminal)")
    rp.set_defaults(func=cmd_reproduce)

    sw = sub.add_parser("sweep", help="grid or Monte Carlo study over configuration keys")
    sw.add_argument("--preset", required=True, help="preset the study starts from")
    sw.add_argument("--controller", help="comma-separated controllers to compare (default: the preset's)")
    sw.add_argument("--grid", action="append", metavar="KEY=v1,v2", help="grid values of a key (repeatable)")
    sw.add_argument("--monte-carlo", type=int, dest="monte_carlo", metavar="N", help="N uniform random samples")
    sw.add_argument(
        "--uniform", action="append", metavar="KEY=lo,hi", help="range of a key for --monte-carlo (repeatable)"
    )
    sw.add_argument("--seed", type=int, default=1, help="seed of the Monte Carlo draws")
    sw.add_argument("--set", action="append", metavar="KEY=VALUE", help="fixed override for every run (repeatable)")
    add_reading_argument(sw)
    sw.add_argument("--out", required=True, help="output folder")
    sw.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    sw.add_argument("--scheduler", help="address of a Dask distributed scheduler")
    sw.add_argument("--no-plots", action="store_true", help="skip the summary plots")
    sw.add_argument("--quiet", action="store_true", help="no progress bar (none either when not a terminal)")
    sw.set_defaults(func=cmd_sweep)

    from iwip_lab.cli import readme_claims

    readme_claims.add_parser(cast(Any, sub)).set_defaults(func=cmd_readme_claims)  # sub makes OneLineParsers

    from iwip_lab.cli import runs as runs_cli

    runs_cli.add_parser(sub)

    from iwip_lab.cli import systems as systems_cli

    systems_cli.add_parser(sub)

    sv = sub.add_parser("serve", help="start the browser lab")
    sv.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1; anything else needs a token)")
    sv.add_argument("--port", type=int, default=8000)
    sv.add_argument(
        "--token", default=None, help="access token (or IWIP_TOKEN); generated when binding beyond loopback"
    )
    sv.set_defaults(func=cmd_serve)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = make_parser().parse_args(argv)
    try:
        checks.runnable_preset(getattr(args, "preset", None), "--preset")  # before any work: one line
        return int(args.func(args))
    except (ConfigError, PresetError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the arguments name could not be read or written
        return checks.report(f"{exc.filename or ''}: {exc.strerror or exc}")


if __name__ == "__main__":  # (``iwip-lab`` is iwip_lab.entry:main, which sets numba's cache folder first)
    sys.exit(main())
