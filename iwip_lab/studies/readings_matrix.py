"""The claim x reading matrix of ``iwip-lab reproduce --readings all|a,b``.

Every reading's plan is the same list of runs (same order, same labels) with that reading's
overrides on them. Runs whose effective configuration is the same under two readings (the
reading does not touch that preset, or only keys the run does not use) are run once and
shared. Each reading's claims are then evaluated on its runs.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from iwip_lab.studies.claim_criteria import Claim
from iwip_lab.studies.report_render import Bullets, Code, Heading, Para, Strong, Table
from iwip_lab.studies.sweep import RunOutcome, RunSpec, run_batch
from sim_core.config.readings import load_reading
from sim_core.config.values import resolve, to_json

VERDICT_WORD = {"reproduced": "holds", "partly": "partly", "not reproduced": "fails", "not checked": "not checked"}


def effective_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """The resolved configuration without what cannot change the run: other controllers'
    gains, and where the uncertainty acts when there is none."""
    cfg = resolve(config)
    active = f"controller.{cfg['controller.name']}."
    out = {
        k: v for k, v in cfg.items() if not (k.startswith("controller.") and k.count(".") >= 2) or k.startswith(active)
    }
    if cfg["uncertainty.dI"] == 0.0 and cfg["uncertainty.dm0"] == 0.0:
        out.pop("uncertainty.target", None)
    out.pop("plant.wheel_width", None)  # drawn in 3D only
    return out


def share_key(spec: RunSpec) -> str:
    """Runs with equal keys give equal logs (and are the same run of the plan)."""
    return json.dumps([spec.group, spec.label, to_json(effective_config(spec.config))], sort_keys=True)


@dataclass
class MatrixRuns:
    """Each reading's outcomes (plan order) and how many runs were shared."""

    outcomes: dict[str, list[RunOutcome]]
    unique: list[tuple[RunOutcome, list[str]]]  # each run executed, with the readings that use it
    planned: int


def run_readings(
    names: Sequence[str],
    plan: Callable[[str], list[RunSpec]],
    workers: int | None = None,
    progress: Callable[[RunOutcome, int, int], None] | None = None,
) -> MatrixRuns:
    """Run every reading's ``plan(reading)``, each distinct run once."""
    plans = {r: plan(r) for r in names}
    first: dict[str, int] = {}
    todo: list[RunSpec] = []
    uses: list[list[str]] = []
    slot: dict[tuple[str, int], int] = {}
    for r in names:
        for spec in plans[r]:
            key = share_key(spec)
            if key not in first:
                first[key] = len(todo)
                todo.append(replace(spec, index=len(todo)))
                uses.append([])
            uses[first[key]].append(r)
            slot[(r, spec.index)] = first[key]
    done = run_batch(todo, workers=workers, progress=progress)
    by_index = {o.index: o for o in done}
    outcomes = {r: [replace(by_index[slot[(r, spec.index)]], index=spec.index) for spec in plans[r]] for r in names}
    return MatrixRuns(
        outcomes=outcomes,
        unique=[(by_index[i], sorted(set(uses[i]), key=list(names).index)) for i in range(len(todo))],
        planned=sum(len(p) for p in plans.values()),
    )


def claims_json(primary: str, claims: Mapping[str, Sequence[Claim]]) -> list[dict[str, Any]]:
    """``claims.json``: the primary reading's claims, each with its verdict under every reading
    (``readings``: a list of ``{reading, verdict, numbers, evidence}``) and ``holds_under``."""
    out = []
    names = list(claims)
    for i, c in enumerate(claims[primary]):
        entry = c.to_json()
        entry["reading"] = primary
        per = []
        for r in names:
            other = claims[r][i]
            if other.key != c.key:
                raise RuntimeError(f"claims out of order under reading {r}: {other.key} vs {c.key}")
            j = other.to_json()
            per.append({k: j[k] for k in ("verdict", "numbers", "evidence", "margins", "fragile")} | {"reading": r})
        entry["readings"] = per
        entry["holds_under"] = [p["reading"] for p in per if p["verdict"] == "reproduced"]
        entry["partly_under"] = [p["reading"] for p in per if p["verdict"] == "partly"]
        out.append(entry)
    return out


def matrix_blocks(primary: str, claims: Mapping[str, Sequence[Claim]], runs: MatrixRuns | None) -> list[Any]:
    """Report blocks: the readings, the claim x reading matrix and, per claim, where it holds."""
    names = list(claims)
    if len(names) < 2:
        return []
    blocks: list[Any] = [
        Heading(2, "Claims under every reading"),
        Para(
            [
                "A reading is a named set of overrides for where the paper is silent (",
                Code("presets/readings/*.toml"),
                f"); the report above is reading {primary}'s. "
                + (
                    f"{runs.planned} planned runs, {len(runs.unique)} distinct (a reading that leaves a run's "
                    "configuration unchanged reuses its run)."
                    if runs
                    else ""
                ),
            ]
        ),
        Bullets([[Code(n), f" ({load_reading(n).title}): ", load_reading(n).rationale] for n in names]),
        Table(
            ["#", "claim", *names],
            [
                [
                    str(i + 1),
                    c.statement,
                    *[_cell(claims[r][i]) for r in names],
                ]
                for i, c in enumerate(claims[primary])
            ],
        ),
        Heading(3, "Where each claim holds"),
        Bullets(
            [
                [
                    f"{i + 1}. {c.statement}: holds under ",
                    ", ".join(r for r in names if claims[r][i].verdict == "reproduced") or "no reading",
                    "; partly under ",
                    ", ".join(r for r in names if claims[r][i].verdict == "partly") or "no reading",
                    ".",
                ]
                for i, c in enumerate(claims[primary])
            ]
        ),
    ]
    return blocks


def _cell(c: Claim) -> Any:
    return [Strong(c.verdict, c.verdict.replace(" ", "-")), ": ", "[fragile] " if c.fragile else "", c.evidence]


MATRIX_RUNS_HEADER = ("run", "readings", "group", "preset", "label", "controller", "status", "success", "ise", "iae")


def matrix_runs_rows(runs: MatrixRuns) -> list[list[Any]]:
    """One row per distinct run, with the readings that share it."""
    return [
        [
            o.index,
            " ".join(rs),
            o.group,
            o.preset,
            o.label,
            o.controller,
            o.status,
            int(o.stable),
            o.metrics["ise"],
            o.metrics["iae"],
        ]
        for o, rs in runs.unique
    ]
