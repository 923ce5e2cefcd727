"""``iwip-lab analyze``: the stability analysis of a preset about the upright (sim_core.analysis)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from typing import Any

from iwip_lab.cli import checks
from sim_core.analysis import Analysis, analyse
from sim_core.analysis.class_one import analyse_system, render
from sim_core.analysis.report import LINEARISATION_ASSUMES, SLIDING_LAWS
from sim_core.analysis.verdict import REACHING_ASSUMES, band_assumes, verification_assumes
from sim_core.analysis.verify import VERIFY_SECONDS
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
    ap.add_argument(
        "--verify-seconds",
        type=float,
        default=VERIFY_SECONDS,
        help=f"length of the headless verification run from the initial condition, s (default {VERIFY_SECONDS:g})",
    )
    ap.add_argument("--no-verify", action="store_true", help="no verification run (the verdict is then 'not verified')")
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
    word, reasons = a.verdict
    lines = [
        f"preset {preset}, reading {reading}, controller {a.controller}",
        f"verdict: {word.upper()}",
        *(f"  because {r}" for r in reasons if word != "verified"),
        f"plant: I_model = {a.I_model:.6g} kg m^2, I_true = {a.I_true:.6g} kg m^2, i2 = {a.i2:.6g} kg m^2, "
        f"m0_model g = {a.m0_model * a.g:.6g} N m, m0_true g = {a.m0_true * a.g:.6g} N m",
        *([f"[{LINEARISATION_ASSUMES}]"] if a.controller in SLIDING_LAWS else []),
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
    lines += gain_check_text(a)
    lines += [f"note: {n}" for n in a.notes]
    return "\n".join(lines)


def gain_check_text(a: Analysis) -> list[str]:
    """The gain-dependent check and the verification run, each labelled by what it assumes."""
    lines = []
    r = a.reaching
    if r is not None:
        lines += [
            f"[{REACHING_ASSUMES}]",
            f"  sigma0 = {r.sigma0:.6g} rad, Psi = {r.psi:.6g} rad/s, b = {r.b:.6g} rad/s per unit of u",
            f"  needed: |u| > {r.u_needed:.6g} (applied torque past {r.tau_needed:.6g} N m;"
            f" the actuator reaches {r.tau_reach:.6g} N m); the law gives {r.u_now:.6g} now",
            "  t_reach = "
            + ("never" if r.t_reach is None else f"{r.t_reach:.4g} s")
            + ", t_fall = "
            + ("none" if r.t_fall is None else f"{r.t_fall:.4g} s")
            + f": {'ok' if r.ok else 'FAILS'}: {r.reason}",
        ]
    b = a.band
    if b is not None:
        lines += [
            f"[{band_assumes(b.dt)}]",
            f"  k1 = {b.k1:.6g}: |sigma| band = {b.sigma_band:.6g} rad, torque swing = {b.tau_swing:.6g} N m"
            f" (actuator {b.tau_reach:.6g} N m)"
            + ("" if b.k1_runaway is None else f", ASTW runaway gain k1* = {b.k1_runaway:.6g}"),
            f"  {'ok' if b.ok else 'FAILS'}: {b.reason}",
        ]
    v = a.verification
    if v is not None:
        k1 = "" if v.peak_k1 is None else f", k1 peak {v.peak_k1:.6g} end {v.final_k1:.6g}"
        lines += [
            f"[{verification_assumes(v.duration)}]",
            f"  diverged {'yes' if v.diverged else 'no'}, final theta1 = {v.final_theta1:.6g} rad,"
            f" max |theta1| = {v.max_abs_theta1:.6g} rad, saturated {100 * v.saturated_fraction:.3g} % of the run{k1}",
            f"  {'ok' if v.ok else 'FAILS'}: {v.reason}",
        ]
    return lines


def main(args: argparse.Namespace, parse_sets: Callable[[Sequence[str]], dict[str, str]]) -> int:
    """Run ``iwip-lab analyze``; returns the exit status."""
    cfg, reading = configuration(args, parse_sets)
    if cfg["system.name"] != "iwip":  # the TORA, the Acrobot: their linear analysis (sim_core/analysis/class_one.py)
        sa = analyse_system(cfg)
        print(json.dumps({"preset": args.preset, **sa.to_json()}, indent=2) if args.json else render(sa, args.preset))
        return 0
    a = analyse(cfg, verify_seconds=None if args.no_verify else args.verify_seconds)
    if args.json:
        print(json.dumps({"preset": args.preset, "reading": reading, **a.to_json()}, indent=2))
    else:
        print(render_text(a, args.preset, reading))
    return 0
