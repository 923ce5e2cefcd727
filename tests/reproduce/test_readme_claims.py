"""``readme-claims`` on a small synthetic ``claims.json``: fragile marks and their footnote, each
reading's headline, the default reading's rule with its alternative, and the wins over
``lab-choices`` with the I they rest on; an older file without margins or fragile flags."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import pytest

from iwip_lab.cli import readme_claims
from iwip_lab.cli.main import main
from iwip_lab.studies import headline
from iwip_lab.studies.reproduce_report import EXPERIMENT_CONTROLLERS

READINGS = ("lab-choices", "astw-theta-remark7", "remark7-plant")
# claim key -> verdict per reading (in READINGS' order), and the readings under which it is fragile
SYNTHETIC = {
    "s2-200": (
        ("not reproduced", "not reproduced", "reproduced"),
        {"remark7-plant": ["stable: +5% from its threshold"]},
    ),
    "s3-rejection": (("partly", "reproduced", "partly"), {"astw-theta-remark7": ["rank: -12% from its threshold"]}),
    "exp-table1": (("reproduced", "reproduced", "not reproduced"), {}),
}


def synthetic(with_fragile: bool = True) -> list[dict[str, Any]]:
    """Three claims under three readings, the default (remark7-plant) primary, as claims.json has them."""
    out = []
    for key, (verdicts, fragile) in SYNTHETIC.items():
        per = []
        for reading, verdict in zip(READINGS, verdicts, strict=True):
            entry = {"reading": reading, "verdict": verdict, "numbers": {"x": 1.0}, "evidence": f"{key} {reading}"}
            if with_fragile:
                entry |= {
                    "margins": {"stable": 0.05} if fragile.get(reading) else {},
                    "fragile": fragile.get(reading, []),
                }
            per.append(entry)
        primary = per[READINGS.index("remark7-plant")]
        claim: dict[str, Any] = {
            "key": key,
            "statement": f"Claim {key} | piped",
            "verdict": primary["verdict"],
            "evidence": "ev",
        }
        claim |= {"reading": "remark7-plant", "readings": per}
        if with_fragile:
            claim |= {"margins": primary["margins"], "fragile": primary["fragile"]}
        out.append(claim)
    return out


def rows(block: str) -> dict[str, list[str]]:
    """The table's rows by their second cell, each split into cells."""
    cells = [[x.strip() for x in re.split(r"(?<!\\)\|", ln)[1:-1]] for ln in block.splitlines() if ln.startswith("| ")]
    return {c[1]: c for c in cells[2:]}


@pytest.fixture(scope="module")
def block() -> str:
    return readme_claims.render(synthetic())


def test_fragile_verdicts_are_marked_and_listed_with_their_reasons(block: str) -> None:
    table = rows(block)
    s2, s3, exp = (table[f"Claim {k} \\| piped"] for k in SYNTHETIC)
    assert s2[2:5] == ["**fails**", "**fails**", "holds\\*"]  # fragile under remark7-plant only
    assert s3[2:5] == ["partly", "holds\\*", "partly"]
    assert exp[2:5] == ["holds", "holds", "**fails**"]
    assert "\\* Fragile under `remark7-plant`: claim 1 (stable: +5% from its threshold)." in block
    assert "Fragile under other readings (reasons in `report.md`): claim 2 (`astw-theta-remark7`)." in block


def test_each_readings_headline_is_counted_from_the_claims(block: str) -> None:
    # by hand from SYNTHETIC: lab-choices 1 / 1 / 1, astw-theta-remark7 2 / 0 / 1, remark7-plant 1 / 1 / 1
    head = rows(block)["**headline**: reproduced / partly / not reproduced"]
    assert head[2:5] == ["1 / 1 / 1", "2 / 0 / 1", "1 / 1 / 1"]
    assert "under the default reading `remark7-plant`: 1 reproduced, 1 partly, 1 not reproduced" in block
    assert readme_claims.table_structure(block) == (list(READINGS), [f"Claim {k} \\| piped" for k in SYNTHETIC])


def test_the_rule_and_its_alternative_name_their_picks_and_headlines(block: str) -> None:
    facts = headline.rule_facts()
    invented = rows(block)["**invented numbers**: distinct pairs / per preset"]
    assert invented[2:5] == [f"{facts.counts['distinct pairs'][n]} / {facts.counts['per preset'][n]}" for n in READINGS]
    assert (
        "Counted as distinct (key, value) pairs (the rule) it picks `remark7-plant` (54; headline 1 / 1 / 1)" in block
    )
    assert (
        "counted per preset it picks `astw-theta-remark7` (472, tied with `voltage-command`; headline 2 / 0 / 1)"
        in block
    )
    # injected facts: the sentence follows them, and a pick missing from claims.json is said so
    other = headline.RuleFacts(
        counts={"distinct pairs": dict.fromkeys(READINGS, 3), "per preset": {"lab-choices": 9, "x": 1}},
        picks={"distinct pairs": "lab-choices", "per preset": "x"},
    )
    text = readme_claims.render(synthetic(), facts=other, wins=[])
    assert "picks `lab-choices` (3, tied with `astw-theta-remark7`, `remark7-plant`; headline 1 / 1 / 1)" in text
    assert "picks `x` (1; headline not in this claims.json)" in text and "wins over" not in text


def test_the_default_readings_wins_name_the_invented_inertia(block: str) -> None:
    # claim 1 (scenario 2) goes from fails under lab-choices to holds; claims 2 and 3 are no wins
    inertia_r7 = 0.3 * 0.05**2 + 1.0 * 0.14**2 + 0.0008  # m l^2 + M L1^2 + i1 of remark7-plant.toml
    inertia_lab = 1.0 * 0.25**2 + 1.0 * 0.3**2 + 0.01  # of _sim-plant.toml
    assert (
        "The default reading's wins over `lab-choices` (claim 1 from fails to holds) rest on an invented I "
        f"(sim-s2: I = {inertia_r7:.4g} kg m^2 under `remark7-plant`, {inertia_lab:.4g} under `lab-choices`)"
    ) in block
    assert "I is invented under every reading." in block
    wins = headline.default_wins(synthetic(), "remark7-plant")
    assert [(w.number, w.presets) for w in wins] == [(1, ("sim-s2",))]
    assert wins[0].inertia["sim-s2"] == pytest.approx((inertia_r7, inertia_lab))
    assert headline.claim_presets("exp-table1") == tuple(
        f"{e}-{c}" for e in ("exp1", "exp2") for c in EXPERIMENT_CONTROLLERS
    )


@pytest.mark.integration  # three renders: several s
def test_an_older_claims_file_without_margins_or_fragile_renders_unmarked(tmp_path: Path) -> None:
    old = synthetic(with_fragile=False)
    path = tmp_path / "claims.json"
    path.write_text(json.dumps(old))
    block = readme_claims.render(readme_claims.load_claims(path))
    assert "\\*" not in "".join(" ".join(r[2:5]) for r in rows(block).values())
    assert "records no margins or fragile flags (an older report): no verdict is marked" in block
    # fields present but empty: nothing marked, and said so
    empty = copy.deepcopy(synthetic())
    for c in empty:
        for e in (c, *c["readings"]):
            e["margins"], e["fragile"] = {}, []
    assert "records its margins yet: none is marked fragile" in readme_claims.render(empty)
    assert main(["readme-claims", "--claims", str(path)]) == 0


def test_the_readme_stays_within_200_lines_with_the_generated_table(block: str) -> None:
    """The README today, and once its block is regenerated (one claim more, as issue 29 adds)."""
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    in_readme = readme_claims.block_of(readme)
    outside = len(readme.splitlines()) - len(in_readme.splitlines())
    rows_now = len(readme_claims.table_structure(in_readme)[1])
    fixed = len(block.splitlines()) - len(SYNTHETIC)  # the generated block's lines beside its claim rows
    assert len(readme.splitlines()) <= 200
    assert outside + fixed + rows_now + 1 <= 200, (outside, fixed, rows_now)
