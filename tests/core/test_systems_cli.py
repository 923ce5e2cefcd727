"""``iwip-lab systems``: one system a line, name first, and its JSON with units and sources."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from iwip_lab.cli.main import main
from sim_core.systems.acrobot import AcrobotParams
from sim_core.systems.tora import ToraParams

ROOT = Path(__file__).resolve().parents[2]


def test_systems_lists_iwip_tora_acrobot_name_first(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["systems"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["iwip", "tora", "acrobot"]
    assert all(len(line.split()) > 1 for line in lines)  # a description after the name


def test_systems_json_gives_the_benchmarks_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["systems", "--json"]) == 0
    records = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    tora = {p["name"]: p for p in records["tora"]["parameters"]}
    assert (tora["M"]["value"], tora["m"]["value"], tora["e"]["value"]) == (1.3608, 0.096, 0.0592)
    assert (tora["I"]["value"], tora["k"]["value"], tora["k"]["unit"]) == (0.0002175, 186.3, "N/m")
    assert ToraParams().k == tora["k"]["value"] and AcrobotParams().I2 == 0.33
    acro = {p["name"]: p for p in records["acrobot"]["parameters"]}
    assert [acro[k]["value"] for k in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2")] == [
        1.0, 1.0, 1.0, 2.0, 0.5, 1.0, 0.083, 0.33
    ]  # fmt: skip
    assert [c["unit"] for c in records["tora"]["coordinates"]] == ["m", "rad"]
    assert records["acrobot"]["triangular_normal_form"] is False
    assert records["tora"]["triangular_normal_form"] is True


@pytest.mark.integration
def test_the_command_line_entry_point_lists_them() -> None:
    out = subprocess.run(
        [sys.executable, "-c", "import sys; from iwip_lab.entry import main; sys.exit(main(['systems']))"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    ).stdout
    assert [line.split()[0] for line in out.splitlines()] == ["iwip", "tora", "acrobot"]


def test_a_bad_option_exits_2_without_a_traceback() -> None:
    with pytest.raises(SystemExit) as exc:
        main(["systems", "--bogus"])
    assert exc.value.code == 2
