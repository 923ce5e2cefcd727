"""``iwip-lab reproduce --quick`` end to end: files, report, progress, Table 1 against the CLI."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib.image
import pytest

from iwip_lab.studies.reproduce import QUICK_DURATION

pytestmark = pytest.mark.integration  # runs the whole quick reproduction (a process pool)

FIGURES = ("fig3", "fig4", "fig5", "fig6", "fig8", "fig9")
CONTROLLERS = ("smc", "stw", "rise", "astw")
N_RUNS = (
    26  # 4 + 4 + 4 variants of scenarios 1-2, 2 runs of scenario 3, 3 x 4 experiment runs (exp. 1 twice: ideal sensors)
    + 2  # scenario 3 again at dt = 0.2 ms
    + 4  # scenario 2's variants at twice their length
    + 2 * 7  # scenario 2's 200 % on 7 plants with Remark 7's Theta, at the run's length and twice it
)


@pytest.fixture
def repro(quick_reproduction: tuple[Path, str]) -> tuple[Path, str]:
    """The quick reproduction (tests/reproduce/conftest.py): its folder and its stderr."""
    return quick_reproduction


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_output_is_written(repro: tuple[Path, str]) -> None:
    out, _ = repro
    for name in ("report.md", "report.html", "table1.csv", "table1.md", "claims.json", "runs.csv"):
        assert (out / name).stat().st_size > 100, name
    for key in (*FIGURES, "gains"):
        img = matplotlib.image.imread(out / "figures" / f"{key}.png")
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300, key
        assert img[..., :3].std() > 0.05, f"{key} looks blank"
    runs = read_csv(out / "runs.csv")
    assert len(runs) == N_RUNS
    assert {r["preset"] for r in runs} >= {f"exp{e}-{c}" for e in (1, 2) for c in CONTROLLERS} | {
        "sim-s1-case1",
        "sim-s1-case2",
        "sim-s2",
        "sim-s3-astw",
        "sim-s3-stw",
    }


def test_progress_off_a_terminal_is_one_note_per_stage_and_no_line_per_run(repro: tuple[Path, str]) -> None:
    _, err = repro  # stderr was a StringIO: not a terminal, so no bar (iwip_lab/studies/progress.py)
    assert not [ln for ln in err.splitlines() if re.match(r"\[\s*\d+/\d+\]", ln) or "run/s" in ln]
    notes = [ln for ln in err.splitlines() if ln.startswith("reproduce: ")]
    assert notes[0] == f"reproduce: {N_RUNS} runs (quick), reading remark7-plant"
    assert [ln.split(":")[1].strip() for ln in notes[1:-2]] == [f"seed {s}" for s in range(2, 11)]
    assert notes[-2].startswith("reproduce: x2 length: ") and notes[-1] == "reproduce: figures"


def test_report_lists_every_claim_with_its_verdict_and_links_resolve(repro: tuple[Path, str]) -> None:
    out, _ = repro
    claims = json.loads((out / "claims.json").read_text())
    md = (out / "report.md").read_text()
    page = (out / "report.html").read_text()
    assert len(claims) >= 12
    assert {c["verdict"] for c in claims} <= {"reproduced", "partly", "not reproduced"}
    counts = {v: sum(c["verdict"] == v for c in claims) for v in ("reproduced", "partly", "not reproduced")}
    assert (
        f"{counts['reproduced']} reproduced, {counts['partly']} partly, {counts['not reproduced']} not reproduced" in md
    )
    summary = {}
    for ln in md.splitlines():
        m = re.match(r"\| (\d+) \| (.+?) \| .+? \| \*\*(.+?)\*\* \|", ln)
        if m:
            summary[int(m.group(1))] = (m.group(2), m.group(3))
    assert [summary[i + 1] for i in range(len(claims))] == [(c["statement"], c["verdict"]) for c in claims]
    for c in claims:
        assert c["criterion"] in md and c["evidence"] in md
    # every relative link of both reports points at a file that exists
    targets = set(re.findall(r"\]\(([^)]+)\)", md)) | set(re.findall(r'(?:href|src)="([^"]+)"', page))
    assert {f"figures/{k}.png" for k in FIGURES} <= targets and "table1.csv" in targets
    for target in targets:
        assert (out / target).is_file(), target


CLI_RUNS = """
import contextlib, io, json, sys
from iwip_lab.cli.main import main
answers = []
for preset, duration in json.loads(sys.argv[1]):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(["simulate", "--preset", preset, "--duration", duration, "--json"])
    answers.append({"status": status, "stdout": out.getvalue()})
print(json.dumps(answers))
"""


def cli_json(runs: list[tuple[str, float]]) -> list[dict[str, Any]]:
    """The independent path: the CLI's own ``simulate --json`` of each (preset, duration), in a
    fresh process (one for all runs: the import is most of a run's cost)."""
    argv = json.dumps([(preset, repr(duration)) for preset, duration in runs])
    proc = subprocess.run(
        [sys.executable, "-c", CLI_RUNS, argv], capture_output=True, text=True, check=True, timeout=300
    )
    answers = json.loads(proc.stdout)
    assert [a["status"] for a in answers] == [0] * len(runs), proc.stderr
    return [json.loads(a["stdout"]) for a in answers]


def test_table1_equals_iwip_lab_simulate(repro: tuple[Path, str]) -> None:
    out, _ = repro
    rows = read_csv(out / "table1.csv")
    assert [(int(r["experiment"]), r["controller"]) for r in rows] == [(e, c) for e in (1, 2) for c in CONTROLLERS]
    cli = cli_json([(r["preset"], QUICK_DURATION[f"exp{r['experiment']}"]) for r in rows])
    for row, ref in zip(rows, cli, strict=True):
        assert row["preset"] == f"exp{row['experiment']}-{row['controller']}"
        assert float(row["t_end"]) == ref["t_end"]  # whole 6 ms steps: 8 s runs to 1333 x 6 ms = 7.998 s
        assert abs(ref["t_end"] - QUICK_DURATION[f"exp{row['experiment']}"]) < 0.006
        assert row["status"] == ref["status"]
        assert float(row["ise"]) == ref["metrics"]["ise"], row  # exact: both print the shortest round-trip repr
        assert float(row["iae"]) == ref["metrics"]["iae"], row
    md = (out / "table1.md").read_text()
    for ref, row in zip(cli, rows, strict=True):
        assert f"{ref['metrics']['ise']:.4g}" in md and f"{ref['metrics']['iae']:.4g}" in md, row


def test_table1_claim_agrees_with_table1_csv(repro: tuple[Path, str]) -> None:
    """The verdict recomputed from the CSV, independently of the claim's own code."""
    out, _ = repro
    rows = read_csv(out / "table1.csv")
    held = 0
    for e in ("1", "2"):
        for m in ("ise", "iae"):
            vals = {r["controller"]: float(r[m]) for r in rows if r["experiment"] == e}
            held += min(vals, key=vals.__getitem__) == "astw"
    expected = {4: "reproduced", 0: "not reproduced"}.get(held, "partly")
    claim = next(c for c in json.loads((out / "claims.json").read_text()) if c["key"] == "exp-table1")
    assert claim["verdict"] == expected
