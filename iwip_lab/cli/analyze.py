"""``iwip-lab analyze``: the stability analysis of a preset about the upright (sim_core.analysis)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from typing import Any

from iwip_lab.cli import checks
from sim_core.analysis import Analysis, analyse
from sim_core.config.scenario import Scenario


def add_parser(sub: argparse._SubParsersAction[Any]) -> argparse.ArgumentParser:
    """Register ``analyze`` on the CLI's subparsers."""
    ap = sub.add_parser(
        "analyze", help="closed-loop eigenvalues, zero dynamics, inertia margin and sampled poles about the upright"
    )
    ap.add_argument("--preset", required=True, help="preset to analyse (e.g. sim-s2)")
    ap.add_argument(
        "--reading", help="reading of the paper to apply (default: the default reading; `iwip-lab readings`)"
    )
    ap.add_argument("--variant", type=int, help="apply the preset's variant number N (0-based)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a configuration key (repeatable)")
    ap.add_argument("--json", action="store_true", help="print the analysis as JSON")
    return ap


def configuration(
    args: argparse.Namespace, parse_sets: Callable[[Sequence[str]], dict[str, str]]
) -> tuple[dict[str, Any], str]:
    """(resolved configuration, reading name) the arguments describe: the scenario (preset,
    reading, variant) by :mod:`sim_core.config.scenario`'s rule, then ``--set``."""
    scenario = Scenario(args.preset, reading=args.reading, variant=args.variant)
    with checks.variant_option(args.variant):
        return scenario.config(dict(parse_sets(args.set or []))), scenario.reading_name


def _c(z: complex) -> str:
    if abs(z) < 1e-12:
        return "0"
    if abs(z.imag) < 1e-12 * max(1.0, abs(z.real)):
        return f"{z.real:.6g}"
    return f"{z.real:.6g} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.6g}j"


def render_text(a: Analysis, preset: str, reading: str) -> str:
    """The analysis as a short human-readable report."""
    lines = [
        f"preset {preset}, reading {reading}, controller {a.controller}",
        f"plant: I_model = {a.I_model:.6g} kg m^2, I_true = {a.I_true:.6g} kg m^2, i2 = {a.i2:.6g} kg m^2, "
        f"m0_model g = {a.m0_model * a.g:.6g} N m, m0_true g = {a.m0_true * a.g:.6g} N m",
        f"closed-loop Jacobian ({a.jacobian_method}), state [theta1, theta1_dot, theta2_dot]:",
        "  eigenvalues (1/s): " + (", ".join(_c(z) for z in a.eigenvalues) or "none"),
    ]
    zd = a.zero_dynamics
    if zd is not None:
        ca, cb, cc = zd.coefficients
        lines += [
            f"zero dynamics on sigma = 0 (alpha1 = {a.alpha1:.6g} s): ({ca:.6g}) s^2 + ({cb:.6g}) s + ({cc:.6g}) = 0",
            "  eigenvalues (1/s): "
            + ", ".join(_c(z) for z in zd.eigenvalues)
            + ("  stable" if zd.stable else "  UNSTABLE" if ca != 0 else "  boundary (dI = alpha1): not stable"),
        ]
    mg = a.margin
    if mg is not None:
        if mg.dI_max is not None:
            lines.append(
                f"inertia margin ({mg.method}): stable iff dI = I_true - I_model < {mg.dI_max:.6g} kg m^2"
                f" = {mg.percent:.4g} % of I_model; {mg.key_limit}"
            )
        else:
            lines.append(f"inertia margin ({mg.method}): none: {mg.note}")
        lines.append(
            f"  now: dI = {mg.dI:.6g} kg m^2 ({mg.dI_percent:.4g} % of I_model): {'stable' if mg.stable else 'UNSTABLE'}"
        )
    if a.sigma_input_gain is not None:
        lines.append(
            f"input gain of sigma d(sigma_dot)/du = {a.sigma_input_gain:.6g} s"
            + ("" if a.sigma_input_gain > 0 else "  (not positive: the law cannot steer sigma to 0)")
        )
    if a.discrete_poles:
        lines += [
            f"sampled loop at dt = {a.dt:.6g} s ({a.sampled_law}):",
            "  poles z: " + ", ".join(_c(z) for z in a.discrete_poles),
            "  |z| max = "
            + f"{max(abs(z) for z in a.discrete_poles):.6g}"
            + ("  stable" if a.discrete_stable else "  UNSTABLE"),
        ]
    else:
        lines.append(f"sampled loop at dt = {a.dt:.6g} s: none (no equivalent control)")
    lines += [f"note: {n}" for n in a.notes]
    return "\n".join(lines)


def main(args: argparse.Namespace, parse_sets: Callable[[Sequence[str]], dict[str, str]]) -> int:
    """Run ``iwip-lab analyze``; returns the exit status."""
    cfg, reading = configuration(args, parse_sets)
    a = analyse(cfg)
    if args.json:
        print(json.dumps({"preset": args.preset, "reading": reading, **a.to_json()}, indent=2))
    else:
        print(render_text(a, args.preset, reading))
    return 0
