"""The experiment claims over noise seeds: each condition's spread of figures and how many seeds hold it.

The testbed runs have sensor noise drawn from ``sim.seed`` (:mod:`sim_core.model.sensors`, default
1: the lab's seed). A comparison the noise decides cannot rank on one seed, so every experiment
claim is also evaluated on :data:`SEEDS`; the claim keeps its verdict on the lab's seed and reports,
per condition, the median and min-max over the seeds of the figures it compares and on how many
seeds it holds. A verdict that differs on some seed gets the fragile reason
"flips across seeds: k of 10" (k seeds whose verdict is not the lab seed's).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from iwip_lab.studies.claim_criteria import Claim, Results, fmt_g
from iwip_lab.studies.claims_experiments import EXPERIMENT_CHECKS

LAB_SEED = 1
"""``sim.seed``'s default: the seed every other run of the lab uses."""
SEEDS = (LAB_SEED, 2, 3, 4, 5, 6, 7, 8, 9, 10)
"""The lab's seed and the nine after it: a fixed list, consecutive, none chosen by looking at a result."""
EXTRA_SEEDS = SEEDS[1:]
SEED_GROUPS = ("exp1", "exp2")
"""The reproduction's groups run again per seed (experiment 1's ideal-sensor runs have no noise)."""


def experiment_claims(r: Results) -> list[Claim]:
    """The experiment claims of ``r`` (:data:`EXPERIMENT_CHECKS`' order)."""
    return [check(r) for check in EXPERIMENT_CHECKS]


def spread(values: Sequence[float]) -> dict[str, float]:
    """Median, min and max of ``values`` (inf allowed: a time that never came)."""
    arr = np.asarray(values, dtype=float)
    return {"median": float(np.median(arr)), "min": float(np.min(arr)), "max": float(np.max(arr))}


def with_seeds(lab: Claim, per_seed: Sequence[Claim], seeds: Sequence[int] = SEEDS) -> Claim:
    """``lab`` (the claim on the lab's seed, ``per_seed[0]``, perhaps with other checks merged in) with
    its spread over ``seeds``.

    Adds to the numbers, per condition, ``seeds holds <condition>`` (how many seeds hold it) and,
    per figure it compares, ``seeds <figure> median|min|max``; to the evidence the counted
    conditions' summary; to ``fragile`` "flips across seeds: k of n" when k seeds give another verdict.
    """
    if len(per_seed) != len(seeds) or any(c.key != lab.key for c in per_seed):
        raise ValueError(f"{lab.key}: {len(per_seed)} claims for {len(seeds)} seeds")
    if not lab.conditions:  # "not checked": nothing to spread
        return lab
    n = len(seeds)
    numbers: dict[str, Any] = dict(lab.numbers)
    lines = []
    for name, cond in per_seed[0].conditions.items():  # (``lab``'s may hold more: its other checks')
        held = sum(bool(c.conditions[name].holds) for c in per_seed)
        numbers[f"seeds holds {name}"] = held
        labels = _short(cond.figures)
        figs = []
        for fig, label in zip(cond.figures, labels, strict=True):
            s = spread([float(c.numbers[fig]) for c in per_seed])
            numbers.update({f"seeds {fig} {k}": v for k, v in s.items()})
            figs.append(f"{label} {fmt_g(s['median'])} [{fmt_g(s['min'])}, {fmt_g(s['max'])}]")
        if cond.counts or held < n:
            lines.append(f"{name}: {held}/{n}" + (f" ({'; '.join(figs)})" if cond.counts and figs else ""))
    others = [c.verdict for c in per_seed if c.verdict != lab.verdict]
    fragile = lab.fragile
    if others:
        kinds = ", ".join(f"{v} x{others.count(v)}" for v in sorted(set(others)))
        fragile = (*fragile, f"flips across seeds: {len(others)} of {n} give another verdict ({kinds})")
    numbers["seeds"] = n
    numbers["seeds same verdict"] = n - len(others)
    label = f"sim.seed {seeds[0]}-{seeds[-1]}" if list(seeds) == list(range(seeds[0], seeds[0] + n)) else "seeds"
    evidence = (
        f"{lab.evidence}; over {n} noise seeds ({label}), seeds that hold each condition and each figure's median [min, max]: "
        + ", ".join(lines)
    )
    return dataclasses.replace(lab, numbers=numbers, evidence=evidence, fragile=fragile)


def _short(keys: Sequence[str]) -> list[str]:
    """The keys without their common leading words ("push_ise astw", "push_ise stw": "astw", "stw")."""
    words = [k.split(" ") for k in keys]
    common = 0
    while len(words) > 1 and all(len(w) > common + 1 and w[common] == words[0][common] for w in words):
        common += 1
    return [" ".join(w[common:]) for w in words]


def merge_seeds(claims: Sequence[Claim], per_seed: Sequence[Sequence[Claim]]) -> list[Claim]:
    """``claims`` (every claim, the lab's seed) with each experiment claim's seed spread;
    ``per_seed``: the experiment claims (:func:`experiment_claims`) on each of :data:`SEEDS`."""
    by_key: Mapping[str, list[Claim]] = {c.key: [s[i] for s in per_seed] for i, c in enumerate(per_seed[0])}
    return [with_seeds(c, by_key[c.key]) if c.key in by_key else c for c in claims]
