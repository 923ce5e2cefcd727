"""``iwip-lab reproduce --quick --readings all``: the claim x reading matrix, shared runs that
are the runs they replace, and the README's claims table generated from ``claims.json``."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
from pathlib import Path
from typing import Any

import pytest

from iwip_lab.cli import readme_claims
from iwip_lab.cli.main import main
from iwip_lab.studies.claim_criteria import Claim, Verdict
from iwip_lab.studies.readings_matrix import FRAGILE_MARK, claims_json, effective_config, matrix_blocks
from iwip_lab.studies.report_render import to_markdown
from iwip_lab.studies.reproduce import QUICK_DURATION, plan
from sim_core import Simulation
from sim_core import metrics as metrics_mod
from sim_core.config.presets import load_preset
from sim_core.config.readings import BASELINE_READING, reading_names, reading_overrides

pytestmark = pytest.mark.integration  # the quick reproduction under every reading (a process pool)

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str) -> int:
    with contextlib.redirect_stderr(io.StringIO()):
        return main(list(args))


@pytest.fixture(scope="module")
def matrix(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("matrix")
    assert run("reproduce", "--out", str(out), "--quick", "--workers", "2", "--readings", "all") == 0
    return out


def claims_of(out: Path) -> list[dict[str, Any]]:
    return list(json.loads((out / "claims.json").read_text()))


def test_every_claim_has_a_verdict_with_numbers_under_every_reading(matrix: Path) -> None:
    claims = claims_of(matrix)
    names = reading_names()
    assert len(claims) >= 12
    for c in claims:
        per = c["readings"]
        assert sorted(p["reading"] for p in per) == names and per[0]["reading"] == BASELINE_READING
        assert all(p["verdict"] in ("reproduced", "partly", "not reproduced") and p["numbers"] for p in per)
        assert c["holds_under"] == [p["reading"] for p in per if p["verdict"] == "reproduced"]
    md = (matrix / "report.md").read_text()
    page = (matrix / "report.html").read_text()
    assert "## Claims under every reading" in md and "Claims under every reading" in page
    header = next(ln for ln in md.splitlines() if ln.startswith("| # | claim | lab-choices"))
    assert header == "| # | claim | " + " | ".join(p["reading"] for p in claims[0]["readings"]) + " |"
    for i, c in enumerate(claims):  # a row per claim: its number, statement, then a verdict per reading
        row = next(
            cells
            for ln in md.splitlines()
            if len(cells := [x.strip() for x in re.split(r"(?<!\\)\|", ln)[1:-1]]) == len(names) + 2
            and cells[:2] == [str(i + 1), c["statement"]]
        )
        for cell, p in zip(row[2:], c["readings"], strict=True):
            mark = FRAGILE_MARK if p["fragile"] else ""
            assert cell.startswith(f"**{p['verdict']}**{mark}: "), (cell, p)
            assert isinstance(p["margins"], dict)
    for c in claims:
        line = next(
            ln for ln in md.splitlines() if ln.startswith(f"- {claims.index(c) + 1}. {c['statement']}: holds under")
        )
        assert (", ".join(c["holds_under"]) or "no reading") in line


def test_claims_json_and_the_matrix_carry_each_readings_margins_and_fragile_marks() -> None:
    """No runs: two readings' claims, one fragile under one reading only."""

    def claim(verdict: Verdict, fragile: tuple[str, ...], stable: float) -> Claim:
        return Claim(
            "k", "A claim.", "src", "crit", verdict, "ev", {"n": 1.0}, margins={"stable": stable}, fragile=fragile
        )

    claims = {
        "lab-choices": [claim("reproduced", (), 0.5)],
        "paper-alpha1": [claim("not reproduced", ("stable: -14% from its threshold",), -0.14)],
    }
    per = claims_json("lab-choices", claims)[0]["readings"]
    assert [(p["reading"], p["margins"], p["fragile"]) for p in per] == [
        ("lab-choices", {"stable": 0.5}, []),
        ("paper-alpha1", {"stable": -0.14}, ["stable: -14% from its threshold"]),
    ]
    md = to_markdown(matrix_blocks("lab-choices", claims, None))
    row = next(ln for ln in md.splitlines() if ln.startswith("| 1 | A claim."))
    assert "| **reproduced**: ev |" in row
    assert f"| **not reproduced**{FRAGILE_MARK}: ev Fragile: stable: -14% from its threshold. |" in row


def test_shared_runs_equal_the_runs_of_their_own_reading(matrix: Path) -> None:
    """A run shared by several readings is what each reading's own configuration gives."""
    with open(matrix / "matrix_runs.csv", newline="") as fh:
        runs = list(csv.DictReader(fh))
    n_plan = len(plan(quick=True, reading=BASELINE_READING))
    assert n_plan < len(runs) < n_plan * len(reading_names())  # some shared, not all
    shared = next(r for r in runs if r["preset"] == "exp1-smc" and len(r["readings"].split()) > 1)
    for reading in shared["readings"].split():
        cfg = {**load_preset("exp1-smc").overrides, **reading_overrides(reading, "exp1-smc")}
        sim = Simulation({**cfg, "sim.duration": QUICK_DURATION["exp1"]})
        sim.run()
        assert float(shared["ise"]) == metrics_mod.compute(sim.log, sim.dt)["ise"], reading
    # a reading that changes a run's configuration does not share it
    s2 = {r["readings"] for r in runs if r["label"] == "sim-s2: 200 %"}
    assert not any("model-uncertainty" in r and BASELINE_READING in r for r in s2)
    base = effective_config({**load_preset("exp1-stw").overrides, "controller.astw.Theta": 0.0092})
    assert base == effective_config(load_preset("exp1-stw").overrides)  # another law's gain: no effect


def test_a_readings_column_equals_its_own_single_reading_run(matrix: Path, tmp_path: Path) -> None:
    assert run("reproduce", "--out", str(tmp_path), "--quick", "--workers", "2", "--reading", "paper-alpha1") == 0
    alone = {c["key"]: c["verdict"] for c in claims_of(tmp_path)}
    column = {
        c["key"]: next(p["verdict"] for p in c["readings"] if p["reading"] == "paper-alpha1") for c in claims_of(matrix)
    }
    assert alone == column
    assert [p["reading"] for p in claims_of(tmp_path)[0]["readings"]] == ["paper-alpha1"]


def test_bad_readings_lists_exit_2_naming_the_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--out", str(tmp_path), "--quick", "--readings", "lab-choices,nope"]) == 2
    assert "--readings" in capsys.readouterr().err
    assert (
        main(["reproduce", "--out", str(tmp_path), "--quick", "--readings", "lab-choices", "--reading", "paper-alpha1"])
        == 2
    )
    assert "--reading" in capsys.readouterr().err


def test_readme_claims_table_is_the_generators_and_has_a_row_per_claim(matrix: Path, tmp_path: Path) -> None:
    claims = readme_claims.load_claims(matrix / "claims.json")
    generated = readme_claims.render(claims)
    readme = (ROOT / "README.md").read_text()
    in_readme = readme_claims.block_of(readme)
    # same readings (columns) and the same claims (rows), in order; verdicts come from a full run
    assert readme_claims.table_structure(in_readme) == readme_claims.table_structure(generated)
    columns, statements = readme_claims.table_structure(generated)
    assert columns == [p["reading"] for p in claims[0]["readings"]]
    assert statements == [c["statement"].replace("|", "\\|") for c in claims]
    assert f"{len(claims)} claims" in in_readme
    # --write replaces only the block
    copy = tmp_path / "README.md"
    copy.write_text("intro\n\n" + readme_claims.START + "\nold\n" + readme_claims.END + "\n\nafter\n")
    assert main(["readme-claims", "--claims", str(matrix / "claims.json"), "--readme", str(copy), "--write"]) == 0
    text = copy.read_text()
    assert text.startswith("intro\n\n") and text.endswith("\n\nafter\n") and readme_claims.block_of(text) == generated
    assert main(["readme-claims", "--claims", str(tmp_path / "none.json")]) == 2
