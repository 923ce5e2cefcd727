"""The headline's sensitivity: verdict counts per reading, and what each way of counting invented numbers would pick."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from iwip_lab.studies.reproduce import plan
from sim_core.config.readings import (
    BASELINE_READING,
    COUNTING_RULES,
    DEFAULT_COUNTING,
    inertia_of,
    invents_inertia,
    pick_by,
    reading_names,
)

VERDICTS = ("reproduced", "partly", "not reproduced")
RANK = {"not checked": -1, "not reproduced": 0, "partly": 1, "reproduced": 2}


@dataclass(frozen=True)
class RuleFacts:
    """The default reading's rule, computed from the reading and preset files."""

    counts: dict[str, dict[str, int]]  # counting rule -> reading -> invented numbers
    picks: dict[str, str]  # counting rule -> the reading it picks


@dataclass(frozen=True)
class Win:
    """A claim the default reading decides better than ``lab-choices``, and the I its presets rest on."""

    number: int  # the claim's 1-based row
    baseline_verdict: str
    default_verdict: str
    presets: tuple[str, ...]
    inertia: dict[str, tuple[float, float]]  # preset -> (I under the default, I under lab-choices), kg m^2
    invented_under: dict[str, tuple[str, ...]]  # preset -> the readings under which its I is invented


def rule_facts(names: Sequence[str] | None = None) -> RuleFacts:
    """Each counting rule's count per reading and its pick (:func:`sim_core.config.readings.pick_by`)."""
    names = list(names) if names is not None else reading_names()
    counts = {rule: {n: count(n) for n in names} for rule, count in COUNTING_RULES.items()}
    picks = {rule: pick_by(COUNTING_RULES[rule], names) for rule in COUNTING_RULES}
    return RuleFacts(counts=counts, picks=picks)


def headline(claims: Sequence[Mapping[str, Any]], reading: str) -> dict[str, int] | None:
    """(reproduced, partly, not reproduced) counts of ``claims`` under ``reading``; None if absent."""
    verdicts = [next((r["verdict"] for r in c["readings"] if r["reading"] == reading), None) for c in claims]
    if any(v is None for v in verdicts):
        return None
    return {v: verdicts.count(v) for v in VERDICTS}


def claim_presets(key: str) -> tuple[str, ...]:
    """The presets of the reproduction's runs that a claim (by its key: ``s2-...``, ``exp1-...``) reads."""
    prefix = key.split("-", 1)[0]
    found: list[str] = []
    for spec in plan(quick=True, reading=BASELINE_READING):
        if spec.group.split("-", 1)[0].startswith(prefix) and spec.preset and spec.preset not in found:
            found.append(spec.preset)
    return tuple(found)


def default_wins(claims: Sequence[Mapping[str, Any]], default: str) -> list[Win]:
    """The claims whose verdict under ``default`` is better than under ``lab-choices``, with the I of their presets."""
    wins = []
    names = reading_names()
    for i, c in enumerate(claims):
        per = {r["reading"]: r["verdict"] for r in c["readings"]}
        if default not in per or BASELINE_READING not in per or RANK[per[default]] <= RANK[per[BASELINE_READING]]:
            continue
        presets = claim_presets(str(c.get("key", "")))
        wins.append(
            Win(
                number=i + 1,
                baseline_verdict=per[BASELINE_READING],
                default_verdict=per[default],
                presets=presets,
                inertia={p: (inertia_of(default, p)[0], inertia_of(BASELINE_READING, p)[0]) for p in presets},
                invented_under={p: tuple(n for n in names if invents_inertia(n, p)) for p in presets},
            )
        )
    return wins


COUNTING_PHRASE = {"distinct pairs": "counted as distinct (key, value) pairs", "per preset": "counted per preset"}


def counting_phrase(rule: str) -> str:
    """How a counting rule reads in a sentence, ``(the rule)`` after the default reading's."""
    return COUNTING_PHRASE.get(rule, f"counted as {rule}") + (" (the rule)" if rule == DEFAULT_COUNTING else "")
