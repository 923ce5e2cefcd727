"""``iwip-lab simulate``: one run headless, from a scenario, a printed configuration or a replay."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from typing import Any

from iwip_lab.cli import checks
from iwip_lab.cli.checks import CliError
from iwip_lab.cli.readings import add_reading_argument, checked_reading
from sim_core import CONTROLLERS, REGISTRY, Simulation, replay, resolve
from sim_core import metrics as metrics_mod
from sim_core.config.presets import DEFAULT_PRESET
from sim_core.config.scenario import Scenario
from sim_core.config.schema import ConfigError
from sim_core.config.values import to_json
from sim_core.engine.simulation import replay_steps
from sim_core.io.logcsv import column_units, system_table, write_csv
from sim_core.model.actuator import command_unit


def add_parser(sub: argparse._SubParsersAction[Any]) -> argparse.ArgumentParser:
    """Register ``simulate`` on the CLI's subparsers."""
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
    return sp


def parse_sets(items: Sequence[str]) -> dict[str, str]:
    """``--set KEY=VALUE`` items to {key: text}; an unknown key raises ConfigError naming it."""
    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise CliError(f"--set {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        key = key.strip()
        REGISTRY.spec(key)  # unknown key -> ConfigError naming it
        out[key] = value
    return out


def replay_preset(name: Any, path: str) -> None:
    """Refuse (CliError naming the file and its ``preset``) a replay document of a preset this lab does not have."""
    try:
        if not isinstance(name, str):
            raise CliError(f"expected a preset name, got {type(name).__name__}")
        checks.runnable_preset(name, "preset")
    except (CliError, ConfigError) as exc:
        raise CliError(f"--replay {path}: preset: {exc}") from None


def build_simulation(args: argparse.Namespace) -> Simulation:
    """The run the ``simulate`` arguments describe: the scenario (preset, controller, reading,
    variant) by :mod:`sim_core.config.scenario`'s rule with ``--duration`` and ``--set`` on
    top, or a ``--config`` printed by ``--print-config`` with them on top."""
    if args.config and args.reading is not None:
        raise CliError("--reading: not with --config (its configuration already holds a reading's overrides)")
    extra: dict[str, Any] = {}
    if args.duration is not None:
        extra["sim.duration"] = args.duration
    extra.update(parse_sets(args.set or []))
    if not args.config:
        preset = DEFAULT_PRESET if args.preset is None else args.preset
        scenario = Scenario(preset, args.controller, checked_reading(args.reading), args.variant)
        with checks.variant_option(args.variant):
            return Simulation(scenario.overrides(extra), preset=preset, reading=scenario.reading_name)
    doc = checks.read_json(args.config, "--config")
    if not isinstance(doc, dict) or not isinstance(doc.get("config"), dict):
        raise CliError(f"--config {args.config}: expected an object with a 'config' object")
    reading = doc.get("reading") if isinstance(doc.get("reading"), str) else None
    controller = {"controller.name": args.controller} if args.controller else {}
    return Simulation(
        {**doc["config"], **controller, **extra}, preset=doc.get("preset") or args.preset, reading=reading
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run one simulation headless."""
    for path, option in ((args.out, "--out"), (args.mat, "--mat")):
        if path is not None:
            checks.writable(path, option)
    if args.replay:
        doc = checks.read_json(args.replay, "--replay")
        if isinstance(doc, dict) and doc.get("preset") is not None:
            replay_preset(doc["preset"], args.replay)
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
            write_csv(sim.log, fh, command_unit(sim.config), system=sim.config["system.name"])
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
            names, rows = system_table(sim.log, sim.config["system.name"])  # the CSV's columns
            save_log(args.mat, rows, names, {**meta, "config_json": json.dumps(to_json(sim.config))})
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
