"""The export's files, its verification, and one source of truth for the laws."""

from __future__ import annotations

import inspect
import json
import re
import subprocess
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from iwip_lab.cli.main import main
from sim_core.codegen import CodegenError
from sim_core.codegen import export as export_mod
from sim_core.codegen.build import load
from sim_core.codegen.cmodule import generate
from sim_core.codegen.export import DOUBLE_RTOL, ExportError, export, kernel_vectors, relative_errors
from sim_core.config.presets import load_preset
from sim_core.config.values import resolve
from sim_core.controllers import stw

pytestmark = pytest.mark.integration  # builds C with the system compiler

INTERFACE = (
    "typedef double iwip_real;",
    "typedef struct iwip_controller iwip_controller;",
    "void iwip_controller_init(iwip_controller *c);",
    "iwip_real iwip_controller_step(iwip_controller *c, const iwip_real meas[4]);",
    "void iwip_controller_reset(iwip_controller *c);",
)


def exp2(law: str = "astw", **extra: object) -> dict[str, object]:
    return resolve(load_preset("exp2-astw").overrides, {"controller.name": law, **extra})


@pytest.fixture(scope="module")
def double_export(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("double")
    return out, export(exp2(), out, source_lines=("Configuration: preset exp2-astw.",))


def test_files_interface_and_self_containment(double_export: tuple[Path, dict[str, Any]]) -> None:
    out, report = double_export
    names = {p.name for p in out.iterdir()}
    assert {
        "iwip_controller.h",
        "iwip_controller.c",
        "test_vectors.csv",
        "check_vectors.c",
        "iwip_example.ino",
    } <= names
    assert {"README.md", "export_report.json"} <= names
    header = (out / "iwip_controller.h").read_text()
    source = (out / "iwip_controller.c").read_text()
    for line in INTERFACE:
        assert line in header
    assert "struct iwip_controller {" in header  # the complete type is in the header
    assert "preset exp2-astw" in header and "commit" in header
    assert re.findall(r"#include\s*<([^>]+)>", source + header) == ["math.h"]
    for banned in ("malloc", "calloc", "free(", "static iwip_real ", "static int "):
        if banned == "static iwip_real ":
            # translated helpers are static functions, never static data
            assert all("(" in line for line in source.splitlines() if line.startswith(banned))
        else:
            assert banned not in source
    # the gains of the configuration are written in exactly
    assert "c->gains.mu = 0.3382;" in source and "c->state.k1 = 20.0;" in source
    assert report["passed"] is True and report["max_rel_error"] <= DOUBLE_RTOL
    assert report["state_bytes"] == 16  # w and k1, two doubles
    assert report["object_code_bytes"] > 0 and report["ns_per_step"] > 0
    assert json.loads((out / "export_report.json").read_text())["steps"] == report["steps"]


def test_vectors_are_the_kernels_and_the_standalone_check_passes(double_export: tuple[Path, dict[str, Any]]) -> None:
    out, report = double_export
    vec = np.loadtxt(out / "test_vectors.csv", delimiter=",", skiprows=1)
    want, _ = kernel_vectors(exp2())
    np.testing.assert_array_equal(vec, want)  # 17 digits: exact
    assert report["check_vectors"]["exit_status"] == 0
    assert report["check_vectors"]["max_rel_error"] <= DOUBLE_RTOL


def test_float_build_reports_error_and_closed_loop(tmp_path: Path) -> None:
    report = export(exp2(), tmp_path, real="float")
    assert "typedef float iwip_real;" in (tmp_path / "iwip_controller.h").read_text()
    assert "sqrtf(" in (tmp_path / "iwip_controller.c").read_text()
    # single precision: not bit-exact, but close to the kernel on the same measurements
    assert 0.0 < report["max_rel_error"] < 1e-3
    assert report["state_bytes"] == 8
    run = report["float_run"]
    assert run["status"] == "ok" and isinstance(run["meets_criteria"], bool)
    assert run["metrics"]["ise"] == pytest.approx(report["kernel_run"]["metrics"]["ise"], rel=0.5)
    # over ten noise seeds: the lab's seed (1) is the run above, the others differ (noise drives the ISE)
    seeds = report["float_seeds"]
    assert [r["seed"] for r in seeds["seeds"]] == list(range(1, 11))
    assert seeds["seeds"][0]["float"] == run and seeds["seeds"][0]["kernel"] == report["kernel_run"]
    assert len({r["kernel"]["metrics"]["ise"] for r in seeds["seeds"]}) == 10
    assert report["passed"] == (seeds["float_meet"] == 10)
    ratio = seeds["ise_ratio"]
    assert ratio["min"] <= ratio["median"] <= ratio["max"] and ratio["min"] < 1.0 < ratio["max"]  # ranks either way
    assert "over noise seeds 1-10: criteria met on" in (tmp_path / "README.md").read_text()


def _mutated_stw_output() -> str:
    """stw.output with the law's command halved (the law's body is stw.command, translated in turn)."""
    src = textwrap.dedent(inspect.getsource(stw.output.py_func))
    call = "command(p, c, sliding_variable(p, m, d), d)"
    assert call in src
    return src.replace(call, "0.5 * " + call)


def test_changing_a_law_changes_the_c_and_the_vectors_catch_it() -> None:
    cfg = exp2("stw")
    plain = generate(cfg)
    mutated = generate(cfg, sources={"output": _mutated_stw_output()})
    assert plain.source != mutated.source
    assert mutated.source.count("0.5 *") > plain.source.count("0.5 *")
    vec, _ = kernel_vectors(cfg)
    good = load(plain).replay(vec[:, 1:5])
    bad = load(mutated).replay(vec[:, 1:5])
    assert relative_errors(good, vec[:, 5]).max() <= DOUBLE_RTOL
    assert relative_errors(bad, vec[:, 5]).max() > 1e-6


def test_export_fails_when_the_module_drifts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real_generate = export_mod.generate
    monkeypatch.setattr(
        export_mod,
        "generate",
        lambda cfg, **kw: real_generate(cfg, sources={"output": _mutated_stw_output()}, **kw),
    )
    with pytest.raises(ExportError) as err:
        export(exp2("stw"), tmp_path)
    assert err.value.report["passed"] is False and err.value.report["max_rel_error"] > DOUBLE_RTOL


@pytest.mark.parametrize(
    ("body", "what"),
    [
        ("    x = p[0] ** 2.0\n    return x\n", "unsupported operator"),
        ("    while True:\n        pass\n    return 0.0\n", "unsupported statement"),
        ("    i = int(m[0])\n    return p[i]\n", "call of an untranslatable function"),
        ("    return p[999]\n", "no name"),
    ],
)
def test_untranslatable_constructs_fail_loudly(body: str, what: str) -> None:
    source = "def output(p, c, m, d):\n" + body
    with pytest.raises(CodegenError, match=what):
        generate(exp2("stw"), sources={"output": source})


def test_float_c_compiles_strictly_for_every_law(tmp_path: Path) -> None:
    # (the double modules are compiled with the same flags by the equivalence tests)
    for law in ("stw", "astw", "smc", "rise", "lqr"):
        for real in ("float",):
            mod = generate(exp2(law), real=real)
            (tmp_path / "iwip_controller.h").write_text(mod.header)
            (tmp_path / "iwip_controller.c").write_text(mod.source)
            cmd = ["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", "iwip_controller.c"]
            proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr


def test_cli_export_and_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "exp"
    assert main(["export-c", "--preset", "exp1-stw", "--duration", "2", "--out", str(out)]) == 0
    assert "verified" in capsys.readouterr().out
    assert (out / "test_vectors.csv").read_text().count("\n") == 1 + round(2 / 0.006)
    assert main(["export-c", "--preset", "exp1-stw", "--set", "controller.name=none", "--out", str(out)]) == 2
    assert "controller.name" in capsys.readouterr().err
    assert main(["export-c", "--preset", "exp1-stw", "--set", "controller.stw.k1=-1", "--out", str(out)]) == 2
    assert "controller.stw.k1" in capsys.readouterr().err
    assert main(["export-c", "--preset", "nope", "--out", str(out)]) == 2
    assert main(["export-c", "--preset", "exp1-stw", "--reading", "nope", "--out", str(out)]) == 2
    assert "reading" in capsys.readouterr().err
    assert main(["export-c", "--preset", "sim-s1-case1", "--duration", "5000", "--out", str(out)]) == 2
    assert "sim.duration" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["export-c", "--preset", "exp1-stw", "--out", str(out), "--real", "half"])
    assert exc.value.code == 2


def test_a_name_bound_twice_is_a_variable_not_a_folded_constant() -> None:
    source = "def output(p, c, m, d):\n    k = 0\n    if m[0] > 0.0:\n        k = p[Lo.P_THETA]\n    return k\n"
    text = generate(exp2("stw"), sources={"output": source}).source
    assert "    k = 0.0;\n    if ((m[0] > 0.0)) {\n        k = p->theta;" in text
    assert "return k;" in text


def test_the_example_sketch_compiles_and_runs_its_loop(double_export: tuple[Path, dict[str, Any]]) -> None:
    out, _ = double_export
    harness = out.parent / "sketch_harness.c"
    harness.write_text(
        "unsigned long micros(void);\n"
        "static unsigned long now;\n"
        "unsigned long micros(void) { return now; }\n"
        f'#include "{out / "iwip_example.ino"}"\n'
        "int main(void) { int i; setup(); for (i = 0; i < 5; i++) { now += PERIOD_US; loop(); }\n"
        "  return ctl.gains.dt > 0 ? 0 : 1; }\n"
    )
    exe = out.parent / "sketch"
    cmd = ["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(out), "-x", "c", str(harness)]
    cmd += [str(out / "iwip_controller.c"), "-o", str(exe), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([str(exe)]).returncode == 0


def test_cli_reading_goes_into_the_numbers_and_the_header(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sim_core.config.readings import reading_overrides

    over = reading_overrides("astw-theta-remark7", "exp1-astw")
    assert over.get("controller.astw.Theta") == 0.0092  # what this reading changes on exp1
    args = ["export-c", "--preset", "exp1-astw", "--duration", "1", "--reading", "astw-theta-remark7"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    assert "c->gains.theta = 0.0092;" in (tmp_path / "iwip_controller.c").read_text()
    assert "reading astw-theta-remark7" in (tmp_path / "iwip_controller.h").read_text()
