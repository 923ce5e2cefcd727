"""Export a configured controller as a C99 module with test vectors, and verify it.

The files: ``iwip_controller.h``/``.c`` (generated from the kernel's law functions),
``test_vectors.csv`` (measurements in, the kernel's commands out, over the configuration's
duration), ``check_vectors.c`` (a stand-alone replay with timing), ``iwip_example.ino``
(an Arduino-style 6 ms loop) and ``README.md``. Verification compiles the module with the
system compiler, replays the vectors through ctypes and, in double precision, fails unless
every command agrees with the kernel's to ``DOUBLE_RTOL`` relative.
"""

from __future__ import annotations

import json
import math
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sim_core import metrics as metrics_mod
from sim_core.codegen.build import CFLAGS, compiler, load, object_code_bytes
from sim_core.codegen.cmodule import CModule, generate
from sim_core.codegen.systems import measurement_names, system_of
from sim_core.codegen.templates import check_program, example_sketch, readme
from sim_core.codegen.translate import CodegenError
from sim_core.config.schema import ConfigError
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import Simulation
from sim_core.systems import system_class

DOUBLE_RTOL = 1e-12
MAX_VECTOR_STEPS = 1_000_000  # rows of test_vectors.csv (about 100 MB)
STABLE_BAND = 0.05  # rad: the IWIP's closed loop "meets the criteria" if |theta1| stays below this ...
STABLE_WINDOW = 2.0  # s: ... over the run's last seconds, without diverging
# The TORA's and the Acrobot's criterion is Remark 1's "converged" (docs/systems.md, issue 27's bar,
# iwip_lab/studies/remark1.py): |q1| < 1e-3 in q1's unit (m, rad) and |q2| < 1e-2 rad over the last 5 s.
CONVERGED_Q1_BAND = 1e-3  # q1's unit: m on the TORA, rad on the Acrobot
CONVERGED_Q2_BAND = 1e-2  # rad
CONVERGED_WINDOW = 5.0  # s
VECTOR_COLUMNS = ("t", "theta1", "theta1_dot", "theta2", "theta2_dot", "command")  # the IWIP's
FLOAT_SEEDS = tuple(range(1, 11))
"""Noise seeds (``sim.seed``) on which a float build's closed loop is run beside the double kernel's:
on one seed their ISEs differ by a few per cent either way, so one seed cannot rank them."""


class ExportError(Exception):
    """The generated module does not reproduce the kernel (the report says by how much)."""

    def __init__(self, message: str, report: dict[str, Any]) -> None:
        super().__init__(message)
        self.report = report


def project_commit() -> str:
    """The project's git commit (with ``+dirty`` if it has uncommitted changes), or ``unknown``."""
    root = Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return sha + ("+dirty" if dirty else "")


def kernel_vectors(cfg: Mapping[str, Any], duration: float | None = None) -> tuple[np.ndarray, Simulation]:
    """Run ``cfg`` with the kernel; rows of (t, measured theta1 ... theta2_dot, command)."""
    sim = Simulation({**cfg, "controller.backend": "kernel"})
    sim.run(duration)
    log = sim.log
    voltage = bool(sim.config["actuator.motor"])  # the DC-motor model: its command is a voltage
    cmd = log[:, Lo.L_VOLT] if voltage else log[:, Lo.L_TAU]
    vec = np.column_stack([log[:, Lo.L_T], log[:, Lo.L_M_TH1 : Lo.L_M_TH2D + 1], cmd])
    return vec, sim


def vector_columns(system: str = "iwip") -> tuple[str, ...]:
    """The columns of ``test_vectors.csv``: t, the system's measurement names, command."""
    return ("t", *measurement_names(system), "command")


def write_vectors(path: Path, vec: np.ndarray, system: str = "iwip") -> None:
    """``test_vectors.csv``: a header, then one row per step, every number exact (17 digits)."""
    with path.open("w") as fh:
        fh.write(",".join(vector_columns(system)) + "\n")
        for row in vec:
            fh.write(",".join(f"{v:.17g}" for v in row) + "\n")


def relative_errors(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """|got - want| / max(|got|, |want|) per step (0 where both are 0 or both NaN)."""
    scale = np.maximum(np.abs(got), np.abs(want))
    diff = np.abs(got - want)
    same = (got == want) | (np.isnan(got) & np.isnan(want))
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(same, 0.0, diff / np.where(scale > 0, scale, 1.0))
    return np.where(np.isnan(rel), math.inf, rel)


def _tail_max_abs(sim: Simulation, column: int, seconds: float) -> float:
    log = sim.log
    n_tail = max(1, round(seconds / sim.dt))
    return float(np.max(np.abs(log[-n_tail:, column]))) if log.shape[0] else math.nan


def criterion_text(system: str = "iwip") -> str:
    """The closed loop's "meets the criteria", in words."""
    if system == "iwip":
        return f"not diverged and |theta1| < {STABLE_BAND:g} rad over the last {STABLE_WINDOW:g} s"
    unit = system_class(system).coordinates[0].unit
    return (
        f"not diverged, |q1| < {CONVERGED_Q1_BAND:g} {unit} and |q2| < {CONVERGED_Q2_BAND:g} rad over the last "
        f"{CONVERGED_WINDOW:g} s (Remark 1's converged, docs/systems.md)"
    )


def closed_loop_summary(sim: Simulation) -> dict[str, Any]:
    """Status, the stability criterion (:func:`criterion_text`: the IWIP's, or the system's) and the main metrics."""
    m = metrics_mod.json_safe(metrics_mod.compute(sim.log, sim.dt))
    system = system_of(sim.config)
    out: dict[str, Any] = {"status": sim.status, "criterion": criterion_text(system)}
    if system == "iwip":
        tail = _tail_max_abs(sim, Lo.L_TH1, STABLE_WINDOW)
        out |= {"tail_max_abs_theta1": tail, "meets_criteria": (not sim.diverged) and tail < STABLE_BAND}
    else:
        q1 = _tail_max_abs(sim, Lo.L_TH1, CONVERGED_WINDOW)
        q2 = _tail_max_abs(sim, Lo.L_TH2, CONVERGED_WINDOW)
        met = (not sim.diverged) and q1 < CONVERGED_Q1_BAND and q2 < CONVERGED_Q2_BAND
        out |= {"tail_max_abs_q1": q1, "tail_max_abs_q2": q2, "meets_criteria": met}
    out["metrics"] = {k: m.get(k) for k in ("ise", "iae", "settling_time", "chattering", "peak_tau") if k in m}
    return out


def float_seed_runs(module: CModule, cfg: Mapping[str, Any], duration: float | None) -> dict[str, Any]:
    """The float build and the double kernel in closed loop on each of :data:`FLOAT_SEEDS`: per seed
    both runs' :func:`closed_loop_summary`, how many meet the criteria, and the float/double ISE
    ratio's median, min and max."""
    from sim_core.codegen.sil import run_closed_loop

    rows: list[dict[str, Any]] = []
    for seed in FLOAT_SEEDS:
        seeded = {**cfg, "sim.seed": seed, "controller.backend": "kernel"}
        kernel = Simulation(seeded)
        kernel.run(duration)
        rows.append(
            {
                "seed": seed,
                "float": closed_loop_summary(run_closed_loop(module, seeded, duration)),
                "kernel": closed_loop_summary(kernel),
            }
        )
    ratios = [
        float(r["float"]["metrics"]["ise"]) / float(r["kernel"]["metrics"]["ise"])
        for r in rows
        if r["float"]["metrics"].get("ise") and r["kernel"]["metrics"].get("ise")
    ]
    spread = {"median": float(np.median(ratios)), "min": min(ratios), "max": max(ratios)} if ratios else None
    return {
        "seeds": rows,
        "float_meet": sum(bool(r["float"]["meets_criteria"]) for r in rows),
        "kernel_meet": sum(bool(r["kernel"]["meets_criteria"]) for r in rows),
        "ise_ratio": spread,
    }


def _run_check(folder: Path, build: Path, module: CModule) -> dict[str, Any]:
    """Build and run ``check_vectors`` (the stand-alone replay): max error and ns per step."""
    exe = build / "check_vectors"
    cc = compiler()
    cmd = [cc, *CFLAGS, str(folder / "iwip_controller.c"), str(folder / "check_vectors.c"), "-o", str(exe), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CodegenError(f"{' '.join(cmd)} failed:\n{proc.stderr.strip()}")
    tol = DOUBLE_RTOL if module.real == "double" else 1.0
    run = subprocess.run([str(exe), str(folder / "test_vectors.csv"), repr(tol)], capture_output=True, text=True)
    out: dict[str, Any] = {"exit_status": run.returncode}
    for line in run.stdout.splitlines():
        key, _, value = line.partition("=")
        if key in ("steps", "max_rel_error", "ns_per_step"):
            out[key] = float(value)
    return out


def export(
    cfg: Mapping[str, Any],
    out: Path,
    real: str = "double",
    source_lines: tuple[str, ...] = (),
    duration: float | None = None,
) -> dict[str, Any]:
    """Write the module and its companions into ``out``, verify them, return the report.

    Raises :class:`ExportError` (files kept, report attached) if a double build differs from
    the kernel by more than ``DOUBLE_RTOL`` relative on any step.
    """
    seconds = float(cfg["sim.duration"] if duration is None else duration)
    steps = round(seconds / float(cfg["sim.dt"]))
    if steps > MAX_VECTOR_STEPS:
        raise ConfigError(
            "sim.duration", f"{seconds:g} s gives {steps} test vectors, more than {MAX_VECTOR_STEPS} (shorten it)"
        )
    commit = project_commit()
    provenance = "\n".join([*source_lines, f"IWIP Lab commit {commit}, real type {real}."])
    module = generate(cfg, real=real, provenance=provenance)
    vec, ksim = kernel_vectors(cfg, duration)
    out.mkdir(parents=True, exist_ok=True)
    (out / "iwip_controller.h").write_text(module.header)
    (out / "iwip_controller.c").write_text(module.source)
    write_vectors(out / "test_vectors.csv", vec, module.system)
    (out / "check_vectors.c").write_text(check_program())
    (out / "iwip_example.ino").write_text(example_sketch(cfg, module))
    report: dict[str, Any] = {
        "controller": module.controller,
        "system": module.system,
        "real": real,
        "command": module.command,
        "commit": commit,
        "source": list(source_lines),
        "steps": int(vec.shape[0]),
        "kernel_run": closed_loop_summary(ksim),
    }
    with tempfile.TemporaryDirectory(prefix="iwip-cexport-") as tmp:
        build = Path(tmp)
        ctrl = load(module, build)
        got = ctrl.replay(vec[:, 1:5])
        rel = relative_errors(got, vec[:, 5])
        report["max_rel_error"] = float(rel.max()) if rel.size else 0.0
        report["max_abs_error"] = float(np.nanmax(np.abs(got - vec[:, 5]))) if rel.size else 0.0
        report["worst_step"] = int(np.argmax(rel)) if rel.size else 0
        report["state_bytes"] = int(ctrl.lib.iwip_controller_state_size())
        report["struct_bytes"] = int(ctrl.lib.iwip_controller_size())
        report["object_code_bytes"] = object_code_bytes(build / "iwip_controller.o")
        report["check_vectors"] = _run_check(out, build, module)
        report["ns_per_step"] = report["check_vectors"].get("ns_per_step")
    if real == "float":
        from sim_core.codegen.sil import run_closed_loop

        report["tolerance"] = None
        report["float_run"] = closed_loop_summary(run_closed_loop(module, ksim.config, duration))
        report["float_seeds"] = float_seed_runs(module, ksim.config, duration)
        report["passed"] = report["float_seeds"]["float_meet"] == len(FLOAT_SEEDS)
    else:
        report["tolerance"] = DOUBLE_RTOL
        report["passed"] = report["max_rel_error"] <= DOUBLE_RTOL
    (out / "README.md").write_text(readme(module, report))
    (out / "export_report.json").write_text(json.dumps(report, indent=2) + "\n")
    if real == "double" and not report["passed"]:
        raise ExportError(
            f"the C module differs from the kernel by {report['max_rel_error']:.3g} relative at step "
            f"{report['worst_step']} (allowed {DOUBLE_RTOL:g})",
            report,
        )
    return report
