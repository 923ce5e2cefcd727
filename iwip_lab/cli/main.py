"""``iwip-lab``: the lab's command line.

    iwip-lab simulate --preset NAME [--controller NAME] [--duration S] [--set KEY=VALUE ...]
                      [--variant N] [--out run.csv] [--json] [--print-config]
                      [--config run-config.json] [--replay run.json]
    iwip-lab presets [--json]          list the presets
    iwip-lab readings [--json]         list the readings of the paper (--reading NAME on simulate,
                                       sweep, tune, reproduce; reproduce --readings all|a,b: the matrix)
    iwip-lab controllers [--json]      list the controllers and their parameter schemas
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
    iwip-lab analyze --preset NAME [--reading R] [--set KEY=VALUE ...] [--json]
                                       eigenvalues, zero dynamics, inertia margin, sampled poles

Benchmarks: ``./lab bench NAME`` (``bench/``, not part of the wheel).

Bad input exits with status 2 and a message naming the offending key.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any, cast

from iwip_lab.cli import checks
from iwip_lab.cli.checks import CliError, OneLineParser
from iwip_lab.cli.readings import add_reading_argument, checked_reading, cmd_readings
from sim_core import CONTROLLERS, REGISTRY, ConfigError, Simulation, replay, resolve
from sim_core import metrics as metrics_mod
from sim_core.config.presets import DEFAULT_PRESET, PresetError, list_presets, load_preset
from sim_core.config.readings import reading_overrides
from sim_core.config.values import to_json
from sim_core.engine.simulation import replay_steps
from sim_core.io.logcsv import column_units, write_csv
from sim_core.model.actuator import command_unit

__all__ = ["CliError", "build_simulation", "main", "make_parser"]


def _parse_sets(items: Sequence[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise CliError(f"--set {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        key = key.strip()
        REGISTRY.spec(key)  # unknown key -> ConfigError naming it
        out[key] = value
    return out


def build_simulation(args: argparse.Namespace) -> Simulation:
    """The run the ``simulate`` arguments describe (preset, variant, overrides)."""
    layers: list[dict[str, Any]] = []
    preset_name = args.preset
    reading: str | None = None
    if args.config and args.reading is not None:
        raise CliError("--reading: not with --config (its configuration already holds a reading's overrides)")
    if args.config:
        doc = checks.read_json(args.config, "--config")
        if not isinstance(doc, dict) or not isinstance(doc.get("config"), dict):
            raise CliError(f"--config {args.config}: expected an object with a 'config' object")
        layers.append(doc["config"])
        preset_name = doc.get("preset") or preset_name
        reading = doc.get("reading") if isinstance(doc.get("reading"), str) else None
    else:
        preset = load_preset(DEFAULT_PRESET if preset_name is None else preset_name)
        preset_name = preset.name
        layers.append(preset.overrides)
        if args.controller and args.controller != preset.overrides.get("controller.name", "astw"):
            layers.append(preset.controller_gains(args.controller)[0])  # its [gains.*] table, as the lab
        reading = checked_reading(args.reading)
        layers.append(reading_overrides(reading, preset.name))  # on the preset, under its variant
        if args.variant is not None:
            if not 0 <= args.variant < len(preset.variants):
                raise CliError(f"--variant {args.variant}: preset {preset.name} has {len(preset.variants)} variants")
            layers.append(preset.variants[args.variant].overrides)
    extra: dict[str, Any] = {}
    if args.controller:
        extra["controller.name"] = args.controller
    if args.duration is not None:
        extra["sim.duration"] = args.duration
    extra.update(_parse_sets(args.set or []))
    merged: dict[str, Any] = {}
    for layer in (*layers, extra):
        merged.update(layer)
    return Simulation(merged, preset=preset_name, reading=reading)


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run one simulation headless."""
    for path, option in ((args.out, "--out"), (args.mat, "--mat")):
        if path is not None:
            checks.writable(path, option)
    if args.replay:
        doc = checks.read_json(args.replay, "--replay")
        if isinstance(doc, dict) and isinstance(doc.get("config"), dict):
            steps = replay_steps(doc)
            dt = float(resolve(doc["config"])["sim.dt"])
            checks.check_run(steps * dt, dt, key="steps")
        sim = replay(doc)
    else:
        sim = build_simulation(args)
        if args.print_config:
            print(json.dumps({"preset": sim.preset, "reading": sim.reading, "config": to_json(sim.config)}, indent=2))
            return 0
        checks.check_run(float(sim.config["sim.duration"]), sim.dt)
        sim.run()
    if args.out:
        with checks.writing(args.out, "--out"), open(args.out, "w", newline="") as fh:
            write_csv(sim.log, fh)
    if args.mat:
        from sim_core.io.matio import save_log

        meta = {
            "preset": sim.preset,
            "reading": sim.reading or "",
            "controller": sim.config["controller.name"],
            "dt": sim.dt,
            "status": sim.status,
        }
        with checks.writing(args.mat, "--mat"):
            save_log(args.mat, sim.log, sim.columns, {**meta, "config_json": json.dumps(to_json(sim.config))})
    m = metrics_mod.json_safe(metrics_mod.compute(sim.log, sim.dt, **metrics_mod.options(sim.config)))
    cmd_unit = command_unit(sim.config)
    m_units = metrics_mod.units(cmd_unit)
    status = "diverged" if sim.diverged else "ok"
    message = sim.diverged_reason if sim.diverged else f"ran to t = {sim.t:.4f} s"
    if args.json:
        print(
            json.dumps(
                {
                    "preset": sim.preset,
                    "reading": sim.reading,
                    "controller": sim.config["controller.name"],
                    "status": status,
                    "message": message,
                    "t_end": sim.t,
                    "steps": sim.k,
                    "metrics": m,
                    "units": {"metrics": m_units, "columns": column_units(cmd_unit)},
                },
                indent=2,
            )
        )
    else:
        print(f"preset {sim.preset}, reading {sim.reading}, controller {sim.config['controller.name']}: {message}")
        for key, value in m.items():
            unit = f" {m_units[key]}" if m_units.get(key) else ""
            if value is None and key == "settling_time":
                value = "never"
            print(f"  {key:18s} {value:.6g}{unit}" if isinstance(value, float) else f"  {key:18s} {value}")
        if args.out:
            print(f"  wrote {sim.k} rows to {args.out}")
    return 0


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

    return analyze.main(args, _parse_sets)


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

    sp = sub.add_parser("simulate", help="run one simulation headless")
    sp.add_argument("--preset", help=f"preset name (default {DEFAULT_PRESET}; see `iwip-lab presets`)")
    sp.add_argument("--controller", choices=list(CONTROLLERS), help="override the preset's controller")
    sp.add_argument("--duration", type=float, help="simulated seconds (sim.duration)")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a configuration key (repeatable)")
    sp.add_argument("--variant", type=int, help="apply the preset's variant number N (0-based)")
    add_reading_argument(sp)
    sp.add_argument("--out", help="write the log as CSV to this file")
    sp.add_argument("--mat", help="write the log as a MATLAB .mat file (same column names as the CSV)")
    sp.add_argument("--json", action="store_true", help="print status and metrics as JSON")
    sp.add_argument("--print-config", action="store_true", help="print the resolved configuration as JSON and exit")
    sp.add_argument("--config", help="run a configuration printed by --print-config")
    sp.add_argument("--replay", help="re-run a live run's replay document (config + events JSON)")
    sp.set_defaults(func=cmd_simulate)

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
    sw.set_defaults(func=cmd_sweep)

    from iwip_lab.cli import readme_claims

    readme_claims.add_parser(cast(Any, sub)).set_defaults(func=cmd_readme_claims)  # sub makes OneLineParsers

    from iwip_lab.cli import runs as runs_cli

    runs_cli.add_parser(sub)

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
        return int(args.func(args))
    except (ConfigError, PresetError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the arguments name could not be read or written
        return checks.report(f"{exc.filename or ''}: {exc.strerror or exc}")


if __name__ == "__main__":
    sys.exit(main())
