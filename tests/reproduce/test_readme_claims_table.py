"""The README's claims table is, to the character, what the full ``reproduce --readings all``
gives today: a change of the models, the criteria or the presets that moves a verdict or a
number fails here until the table is regenerated (``iwip-lab readme-claims --write``)."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from iwip_lab.cli import readme_claims
from iwip_lab.cli.main import main

pytestmark = pytest.mark.integration  # the full reproduction under every reading

ROOT = Path(__file__).resolve().parents[2]


def test_the_readme_table_equals_the_full_matrix_run(tmp_path: Path) -> None:
    with contextlib.redirect_stderr(io.StringIO()):
        assert main(["reproduce", "--out", str(tmp_path), "--workers", "2", "--readings", "all"]) == 0
    generated = readme_claims.render(readme_claims.load_claims(tmp_path / "claims.json"))
    in_readme = readme_claims.block_of((ROOT / "README.md").read_text())
    assert in_readme.strip() == generated.strip()
