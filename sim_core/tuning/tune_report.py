"""The automatic tuner's report: its gains against the preset's on held-out seeds, and its Markdown."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_core.config.values import resolve
from sim_core.engine.simulation import Simulation
from sim_core.metrics import compute
from sim_core.tuning import steps as T
from sim_core.tuning.class_one import step_for
from sim_core.tuning.tries import frame_for
from sim_core.tuning.units import q1_unit

if TYPE_CHECKING:
    from sim_core.tuning.autotune import TuneResult


def label_of(values: Mapping[str, Any]) -> str:
    """A try's label: its values, the gains' short names."""
    return ", ".join(f"{k.removeprefix(T.A)} = {v:.4g}" for k, v in values.items())


# ---------------------------------------------------------------- the comparison
def compare_gains(base: Mapping[str, Any], tuned: Mapping[str, Any], seeds: Sequence[int]) -> dict[str, Any]:
    """ISE and IAE (whole run, and from the push on if there is one) of the scenario
    ``base`` with its own ASTW gains and with ``tuned`` on top, on the same ``seeds``:
    per seed and medians."""
    cfg_preset = {**base, "controller.name": "astw"}
    cfg_tuned = {**cfg_preset, **tuned}
    push_t = float(resolve(cfg_preset)["push.t"])
    out: dict[str, Any] = {"seeds": list(seeds), "push_t": None if math.isinf(push_t) else push_t}
    for name, cfg in (("preset", cfg_preset), ("tuned", cfg_tuned)):
        rows = []
        for s in seeds:
            sim = Simulation({**cfg, "sim.seed": s})
            sim.run()
            m = T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged)
            row = {"seed": s, "ise": m["ise"], "iae": m["iae"], "diverged": m["diverged"], "balanced": m["balanced"]}
            row.update(
                chattering=m["chattering"],
                saturated_fraction=m["saturated_fraction"],
                settling_time=m["settling_time"],
                recovery_time=m["recovery_time"],
            )
            if math.isfinite(push_t):
                after = compute(sim.log, sim.dt, (push_t, sim.t))
                row["ise_after_push"] = after.get("ise")
                row["iae_after_push"] = after.get("iae")
            rows.append(row)
        med = {}
        for key in COMPARED:
            vals = [r[key] for r in rows if r.get(key) is not None]
            if vals:
                med[key] = float(np.median(vals))
        out[name] = {"runs": rows, "median": med, "diverged": sum(bool(r["diverged"]) for r in rows)}
    lower = {}
    for key in ("ise", "iae"):
        p, t = out["preset"]["median"][key], out["tuned"]["median"][key]
        lower[key] = "tuned" if t < p else ("preset" if p < t else "equal")
    out["lower"] = lower
    out["summary"] = comparison_summary(out)
    return out


# ---------------------------------------------------------------- Markdown
def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _cell(text: Any) -> str:
    return _fmt(text).replace("|", "\\|")


def markdown(r: TuneResult) -> str:
    """The report of ``r`` as Markdown."""
    verdict = "satisfactory" if r.satisfactory else "NOT satisfactory"
    frame = frame_for(r.state.system)
    not_met = [str(s.number) for s in r.steps if not s.met and s.applies]
    lines = [
        f"# 8-step tuning of the ASTW on preset `{r.preset}`",
        "",
        f"Seed {r.seed}: every try runs the preset's scenario on the noise seeds "
        f"{r.seed}..{r.seed + r.budget.seeds - 1} and is judged on their medians. Budget `{r.budget.name}`: "
        f"geometric ratio {r.budget.ratio:g}, at most {r.budget.max_tries} tries per sweep. Result: {verdict}"
        f"{'' if r.completed else ' (stopped early)'}; steps not met: {', '.join(not_met) or 'none'}. "
        "alpha1 and mu are not part of the algorithm and keep the preset's values.",
        "",
        "## Tuned values",
        "",
        "| key | preset | tuned | kept at step |",
        "| --- | --- | --- | --- |",
    ]
    where = {k: n for n in sorted(r.state.chosen) for k in r.state.chosen[n]}
    for k, v in r.tuned.items():
        lines.append(f"| `{k}` | {_fmt(r.state.base.get(k))} | {_fmt(v)} | {where[k]} |")
    if r.comparison:
        lines += ["", *_comparison_md(r.comparison, frame.unit)]
    cols = (
        "settling_time",
        "recovery_time",
        "convergence_time",
        "ise",
        "iae",
        "chattering",
        "saturated_fraction",
        "peak_voltage",
    )
    ise, iae = q1_unit("rad^2 s", frame.unit), q1_unit("rad s", frame.unit)
    heads = ("settling s", "recovery s", "T_c s", f"ISE {ise}", f"IAE {iae}", "chattering N m/s", "saturated", "peak V")
    lines += [
        "",
        f"Settling and recovery times are in a {frame.settle_band:g} {frame.unit} band of {frame.q1}; T_c is their sum (a part that never "
        "settles counts as its whole length); saturated is the share of control steps at the supply voltage; J is "
        "steps 5-7's cost.",
    ]
    for s in r.steps:
        st = step_for(s.number, r.state.system)
        if not st.applies:
            lines += ["", f"## Step {s.number}: {st.instruction}", "", f"Not run: {st.skipped}"]
            continue
        lines += [
            "",
            f"## Step {s.number}: {st.instruction}",
            "",
            f"Unlocks: {', '.join(f'`{k}`' for k in st.unlocks)}. Met means: {st.met_means}",
            "",
            "| try | " + " | ".join(heads) + " | balanced | J | met | readout |",
            "| --- | " + " | ".join("---" for _ in heads) + " | --- | --- | --- | --- |",
        ]
        for t in s.tries:
            m = t.metrics or {}
            ro = t.readout
            cells = [t.label, *(m.get(c) for c in cols), m.get("balanced")]
            cells += [ro.values.get("cost") if ro else None, bool(ro and ro.met), ro.explanation if ro else ""]
            lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        kept = label_of(s.kept) if s.kept else "nothing"
        lines += ["", f"Kept: {kept}; step {'met' if s.met else 'NOT met'}. {s.note}"]
    return "\n".join(lines) + "\n"


COMPARED = {
    "ise": "ISE (rad^2 s)",
    "iae": "IAE (rad s)",
    "ise_after_push": "ISE from the push on (rad^2 s)",
    "iae_after_push": "IAE from the push on (rad s)",
    "chattering": "chattering (N m/s)",
    "saturated_fraction": "saturated share of the run",
}


def comparison_summary(c: Mapping[str, Any]) -> str:
    """One sentence: which gains have the lower median ISE and IAE, by how much."""
    parts = []
    for key, name in (("ise", "ISE"), ("iae", "IAE")):
        p, t = c["preset"]["median"][key], c["tuned"]["median"][key]
        if t < p:
            parts.append(
                f"the tuned gains have the lower median {name} ({t:.4g} vs {p:.4g}, {100 * (1 - t / p):.0f} % lower)"
            )
        elif p < t:
            parts.append(
                f"the preset's gains have the lower median {name} ({p:.4g} vs {t:.4g}, {100 * (1 - p / t):.0f} % lower)"
            )
        else:
            parts.append(f"both have the same median {name} ({p:.4g})")
    return "On the same runs, " + "; ".join(parts) + "."


def _comparison_md(c: Mapping[str, Any], unit_q1: str = "rad") -> list[str]:
    p, t = c["preset"]["median"], c["tuned"]["median"]
    rows = [
        "## Tuned gains vs the preset's own gains (same runs, held-out seeds)",
        "",
        f"Noise seeds {c['seeds'][0]}..{c['seeds'][-1]} ({len(c['seeds'])} runs per gain set, none used by the tries), "
        f"medians. Diverged runs: preset {c['preset']['diverged']}, tuned {c['tuned']['diverged']}. "
        + comparison_summary(c),
        "",
        "| median | preset's gains | tuned gains | lower |",
        "| --- | --- | --- | --- |",
    ]
    for key, name in COMPARED.items():
        name = name.replace("(rad", f"({unit_q1}")
        if key in p and key in t:
            lower = "tuned" if t[key] < p[key] else ("preset" if p[key] < t[key] else "equal")
            rows.append(f"| {name} | {p[key]:.4g} | {t[key]:.4g} | {lower} |")
    return rows
