"""The C export on the TORA and the Acrobot (issue 27, Remark 1): the kernel's laws on the system's
sigma and torque, translated from the system modules, verified against the kernel to 1e-12.

Oracles: the compiled kernel's log (the commands it applied on the measurements it took); the
system modules' non-jitted ``sigma_of``/``torque_of`` (``.py_func``) and, independently of the
packed vectors, the system classes' own Python ``desired``/``theta``/``upsilon``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from iwip_lab.cli.main import main
from sim_core import Simulation
from sim_core import metrics as metrics_mod
from sim_core.codegen import export as export_mod
from sim_core.codegen.build import CFLAGS, load
from sim_core.codegen.cmodule import EXPORTABLE, CModule, generate
from sim_core.codegen.export import (
    DOUBLE_RTOL,
    ExportError,
    closed_loop_summary,
    export,
    kernel_vectors,
    relative_errors,
)
from sim_core.codegen.sil import CBackend, run_closed_loop
from sim_core.config.presets import load_preset
from sim_core.config.values import pack, resolve
from sim_core.engine import layout as Lo
from sim_core.systems import acrobot, get_system, tora

pytestmark = pytest.mark.integration  # builds C with the system compiler

PRESETS = {"tora": "tora-rtac", "acrobot": "acrobot-spong"}
MODULES = {"tora": tora, "acrobot": acrobot}
COLUMNS = ["t", "q1", "q1_dot", "q2", "q2_dot", "command"]


def config(system: str, **extra: Any) -> dict[str, Any]:
    return resolve(load_preset(PRESETS[system]).overrides, extra)


@pytest.fixture(scope="module", params=sorted(PRESETS))
def double_export(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The preset's whole 30 s exported through the CLI (double), with its report."""
    system = request.param
    out = tmp_path_factory.mktemp(system)
    code = main(["export-c", "--preset", PRESETS[system], "--out", str(out), "--json"])
    return system, out, code


def test_export_verifies_against_the_kernel(double_export: Any) -> None:
    system, out, code = double_export
    assert code == 0
    report = json.loads((out / "export_report.json").read_text())
    assert report["system"] == system and report["passed"] is True
    assert report["max_rel_error"] <= DOUBLE_RTOL and report["steps"] == 30000
    assert report["check_vectors"]["exit_status"] == 0  # the stand-alone replay agrees too
    # the vectors are the kernel's run, in the system's names
    with (out / "test_vectors.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == COLUMNS
    vec, _ = kernel_vectors(config(system))
    np.testing.assert_array_equal(np.array(rows[1:], dtype=float), vec)
    # the C holds this system's formulas, translated, and not the other's nor the IWIP's sigma
    source = (out / "iwip_controller.c").read_text()
    other = "acrobot" if system == "tora" else "tora"
    assert f"iwip_{system}_sigma_of" in source and f"iwip_{system}_torque_of" in source
    assert f"iwip_{other}_" not in source and "sliding_variable" not in source
    assert f'#define IWIP_SYSTEM "{system}"' in (out / "iwip_controller.h").read_text()
    # the kernel's run meets the system's own criterion (Remark 1's converged)
    assert report["kernel_run"]["meets_criteria"] is True
    assert report["kernel_run"]["tail_max_abs_q1"] < 1e-3


def test_the_sketch_reads_the_systems_coordinates_and_compiles(double_export: Any) -> None:
    _, out, _ = double_export
    sketch = (out / "iwip_example.ino").read_text()
    assert "read_q1()" in sketch and "read_theta1" not in sketch
    harness = out / "harness.c"
    harness.write_text(
        "unsigned long micros(void);\nstatic unsigned long now;\nunsigned long micros(void) { return now; }\n"
        f'#include "{out / "iwip_example.ino"}"\n'
        "int main(void) { int i; setup(); for (i = 0; i < 5; i++) { now += PERIOD_US; loop(); } return 0; }\n"
    )
    cmd = ["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(out), "-x", "c", str(harness)]
    proc = subprocess.run([*cmd, str(out / "iwip_controller.c"), "-o", str(out / "sketch"), "-lm"], capture_output=True)
    assert proc.returncode == 0, proc.stderr.decode()
    assert subprocess.run([str(out / "sketch")]).returncode == 0


@pytest.mark.parametrize("system", sorted(PRESETS))
@pytest.mark.parametrize("law", EXPORTABLE)
def test_every_law_on_the_system_equals_the_kernel(system: str, law: str) -> None:
    """Every exportable law on the system's sigma (LQR: its own gains), 8 s with a push at 2 s."""
    cfg = config(system, **{"controller.name": law, "sim.duration": 8.0, "push.t": 2.0, "push.force": 0.5})
    vec, _ = kernel_vectors(cfg)
    got = load(generate(cfg)).replay(vec[:, 1:5])  # the exported module: the configuration's numbers in it
    rel = relative_errors(got, vec[:, 5])
    assert rel.max() <= DOUBLE_RTOL, f"step {int(rel.argmax())}: C {got[rel.argmax()]!r} vs {vec[rel.argmax(), 5]!r}"
    assert np.any(vec[:, 5] != 0.0)
    # the software-in-the-loop backend (built from the defaults, the numbers written through its setters)
    backend = CBackend({**cfg, "controller.backend": "c"}, pack(cfg))
    backend.reset(cfg, pack(cfg))
    assert np.array_equal([backend.ctrl.step(row) for row in vec[:, 1:5]], got)


def _states(system: str) -> np.ndarray:
    rng = np.random.default_rng(27)
    scale = np.array([0.02, 0.1, 0.3, 1.0]) if system == "tora" else np.array([0.1, 0.3, 0.3, 1.0])
    return rng.uniform(-1.0, 1.0, size=(8, 4)) * scale


@pytest.mark.parametrize("system", sorted(PRESETS))
def test_compiled_step_equals_the_modules_python_formulas(system: str) -> None:
    """One ASTW step from t = 0 (k1 = k1(0), w = 0) on a handful of states: the C's sigma and torque
    equal the module's non-jitted sigma_of/torque_of and the system class's own Theta, Upsilon, y_d."""
    cfg = config(system)
    module = generate(cfg)
    ctrl = load(module)
    plant = get_system(system)  # the preset's parameters are the module's defaults (Bupp, Spong)
    pm, dv = plant.packed(), np.array([-1.0, *plant.design_vector()])
    dv[1] = cfg["controller.astw.alpha1"]
    assert ctrl.get("g_sign_phi") == -1.0  # y = q2: Phi = -alpha1 (docs/systems.md, the sign flips)
    design = dataclasses.replace(plant.design, alpha1=cfg["controller.astw.alpha1"])
    cls_sys = type(plant)(plant.params, design)
    k1 = cfg["controller.astw.k1_0"]
    mod = MODULES[system]
    for q1, q1d, q2, q2d in _states(system):
        ctrl.init()
        tau_c = ctrl.step(np.array([q1, q1d, q2, q2d]))
        sigma = mod.sigma_of.py_func(pm, dv, q1, q1d, q2, q2d)
        u = -k1 * math.sqrt(abs(sigma)) * math.copysign(1.0, sigma)
        tau_py = mod.torque_of.py_func(pm, q1, q1d, q2, q2d, -u)
        assert ctrl.get("d_sigma") == pytest.approx(sigma, rel=1e-12, abs=0)
        assert tau_c == pytest.approx(tau_py, rel=1e-12, abs=0)
        # the class's formulas: sigma (31) on q2 with y_d, and tau = Theta u' + Upsilon
        q, qd = np.array([q1, q2]), np.array([q1d, q2d])
        y_d, y_d_dot = cls_sys.desired(q, qd)
        sigma_cls = (y_d - q2) + design.alpha1 * (y_d_dot - q2d)
        assert ctrl.get("d_sigma") == pytest.approx(sigma_cls, rel=1e-9, abs=1e-15)
        tau_cls = cls_sys.theta(q) * (-u) + cls_sys.upsilon(q, qd)
        assert tau_c == pytest.approx(tau_cls, rel=1e-9, abs=1e-12)


def _with_wrong_model(module: CModule, field: str, factor: float) -> CModule:
    line = next(x for x in module.source.splitlines() if x.startswith(f"    c->gains.{field} = "))
    value = float(line.split("=")[1].strip(" ;()"))
    wrong = line.replace(line.split("=")[1], f" {value * factor!r};")
    assert wrong != line
    return dataclasses.replace(module, source=module.source.replace(line, wrong))


@pytest.mark.parametrize(("system", "field"), [("tora", "model_me"), ("acrobot", "model_g1")])
def test_a_wrong_system_parameter_in_the_c_fails_the_verification(
    system: str, field: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The controller's model off by 1 % in the C only: the export's verification fails."""
    real_generate = export_mod.generate
    monkeypatch.setattr(
        export_mod, "generate", lambda cfg, **kw: _with_wrong_model(real_generate(cfg, **kw), field, 1.01)
    )
    with pytest.raises(ExportError) as err:
        export(config(system), tmp_path, duration=2.0)
    assert err.value.report["passed"] is False and err.value.report["max_rel_error"] > 1e-4


@pytest.mark.parametrize("system", sorted(PRESETS))
def test_software_in_the_loop_runs_the_kernels_experiment(system: str) -> None:
    """controller.backend = c on the system: the same run as the kernel's, the system's criterion met."""
    cfg = {**load_preset(PRESETS[system]).overrides, "sim.duration": 12.0}
    kernel, c = Simulation(cfg), Simulation({**cfg, "controller.backend": "c"})
    kernel.run()
    c.run()
    assert c.status == kernel.status == "ok" and c.k == kernel.k
    np.testing.assert_array_equal(c.log[:, Lo.L_M_TH1 : Lo.L_M_TH2D + 1], kernel.log[:, Lo.L_M_TH1 : Lo.L_M_TH2D + 1])
    assert relative_errors(c.log[:, Lo.L_TAU], kernel.log[:, Lo.L_TAU]).max() <= DOUBLE_RTOL
    np.testing.assert_allclose(c.log[:, Lo.L_SIGMA], kernel.log[:, Lo.L_SIGMA], rtol=1e-12, atol=0)
    mk, mc = metrics_mod.compute(kernel.log, kernel.dt), metrics_mod.compute(c.log, c.dt)
    assert mc["ise"] == pytest.approx(mk["ise"], rel=1e-9)
    # the closed loop of the exported double module, the system's band: |q1| < 1e-3 (m or rad), |q2| < 1e-2 rad
    run = closed_loop_summary(run_closed_loop(generate(resolve(cfg)), resolve(cfg)))
    assert run["meets_criteria"] is True and "q1" in run["criterion"]
    assert run["tail_max_abs_q1"] < 1e-3 and run["tail_max_abs_q2"] < 1e-2


def test_the_band_is_the_systems_not_the_iwips_theta1() -> None:
    """The TORA with its model's e a third of the plant's (Remark 1's 200 %, beyond the margin: the cart
    is not regulated, docs/systems.md): within the IWIP's 0.05 rad band, not within the TORA's 1e-3 m."""
    cfg = {**load_preset("tora-rtac").overrides, "uncertainty.param": "tora.e", "uncertainty.target": "model"}
    sim = Simulation({**cfg, "uncertainty.dparam": -67.0})
    sim.run()
    q1 = np.abs(sim.log[:, Lo.L_TH1])
    assert sim.status == "ok" and q1[-2000:].max() < 0.05 and q1[-5000:].max() > 1e-3
    summary = closed_loop_summary(sim)
    assert summary["meets_criteria"] is False and summary["tail_max_abs_q1"] == q1[-5000:].max()


@pytest.mark.parametrize("system", sorted(PRESETS))
def test_float_builds_compile_strictly_for_every_law(system: str, tmp_path: Path) -> None:
    for law in EXPORTABLE:
        mod = generate(config(system, **{"controller.name": law}), real="float")
        (tmp_path / "iwip_controller.h").write_text(mod.header)
        (tmp_path / "iwip_controller.c").write_text(mod.source)
        cmd = ["cc", *CFLAGS, "-c", "iwip_controller.c"]
        proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
        assert proc.returncode == 0, f"{law}: {proc.stderr}"
        assert "sinf(" in mod.source or law == "lqr"  # the float math functions, not double's
