"""The exported C module against the kernel: every law, the paper's presets, 1e-12 relative.

The oracle is the compiled kernel (numba): its log gives the measurements the controller
saw and the command the actuator applied. The C module (compiled with the system compiler,
once per law) is driven through ctypes on the same measurements.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest

from sim_core.codegen.cmodule import EXPORTABLE, generate
from sim_core.codegen.export import DOUBLE_RTOL, kernel_vectors, relative_errors
from sim_core.codegen.sil import CBackend
from sim_core.config.presets import load_preset
from sim_core.config.readings import iwip_presets
from sim_core.config.values import pack, resolve
from sim_core.controllers import CONTROLLERS

pytestmark = pytest.mark.integration  # builds C with the system compiler

PRESETS = list(iwip_presets())  # the IWIP's (the TORA's and the Acrobot's: test_cexport_systems.py)
EVERY_LAW_ON = ("exp1-astw", "exp2-astw", "sim-s1-case1", "sim-s2", "sim-s3-astw")


def _cases() -> list[tuple[str, int | None, str | None]]:
    cases: list[tuple[str, int | None, str | None]] = []
    for name in PRESETS:
        preset = load_preset(name)
        cases.append((name, None, None))
        cases += [(name, i, None) for i in range(len(preset.variants))]
    cases += [(name, None, law) for name in EVERY_LAW_ON for law in EXPORTABLE]
    return cases


def config_of(preset: str, variant: int | None, law: str | None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    pre = load_preset(preset)
    layers: list[dict[str, Any]] = [pre.overrides]
    if variant is not None:
        layers.append(pre.variants[variant].overrides)
    if law is not None:
        layers.append({"controller.name": law})
    return resolve(*layers, extra or {})


@pytest.fixture(scope="module")
def backends() -> dict[str, CBackend]:
    """One compiled double module per law (the configurations' numbers are loaded per case)."""
    cfgs = {law: resolve({"controller.name": law, "controller.backend": "c"}) for law in EXPORTABLE}
    return {law: CBackend(cfg, pack(cfg)) for law, cfg in cfgs.items()}


def replay(backend: CBackend, cfg: dict[str, Any], vec: np.ndarray) -> np.ndarray:
    backend.reset(cfg, pack(cfg))
    out = np.empty(vec.shape[0])
    for i in range(vec.shape[0]):
        out[i] = backend.ctrl.step(vec[i, 1:5])
    return out


@pytest.mark.parametrize(("preset", "variant", "law"), _cases())
def test_c_commands_equal_the_kernels(
    backends: dict[str, CBackend], preset: str, variant: int | None, law: str | None
) -> None:
    cfg = config_of(preset, variant, law)
    if cfg["controller.name"] not in EXPORTABLE:
        pytest.fail(f"preset {preset} uses a controller without export")
    vec, _ = kernel_vectors(cfg)
    assert vec.shape[0] > 100
    got = replay(backends[cfg["controller.name"]], cfg, vec)
    rel = relative_errors(got, vec[:, 5])
    assert rel.max() <= DOUBLE_RTOL, (
        f"step {int(rel.argmax())}: C {got[rel.argmax()]!r} vs kernel {vec[rel.argmax(), 5]!r}"
    )
    assert_literals_exact(cfg)


def assert_literals_exact(cfg: dict[str, Any]) -> None:
    """The exported file writes every gain and initial state so that it reads back exactly
    (C's strtod rounds correctly, as Python's float does)."""
    module = generate(cfg, provenance="test")
    p = pack(cfg)
    c0 = CONTROLLERS[cfg["controller.name"]].initial_state(cfg)
    written = dict(re.findall(r"^    c->(?:gains|state)\.(\w+) = ([^;]+);", module.source, re.M))

    def value(text: str) -> float:
        special = {"INFINITY": math.inf, "(-INFINITY)": -math.inf}
        return special[text] if text in special else float(text.strip("()"))

    for f in module.gains:
        assert value(written[f.name]) == p[f.slot], f.name
    for f in module.state:
        assert value(written[f.name]) == c0[f.slot], f.name


@pytest.mark.parametrize("law", EXPORTABLE)
@pytest.mark.parametrize(
    "extra",
    [
        # ideal torque actuator with a torque limit that binds, anti-windup on
        {"actuator.motor": False, "actuator.tau_max": 0.3, "sensors.mode": "ideal", "init.theta1": 0.3},
        # the motor driven by the controller's output as a voltage
        {"actuator.command": "voltage"},
        # a sharper push and the plain Euler step of k1
        {"push.force": 30.0, "controller.astw.projection": False},
    ],
    ids=["tau-limit", "voltage-command", "push-plain-euler"],
)
def test_saturation_and_command_options(backends: dict[str, CBackend], law: str, extra: dict[str, Any]) -> None:
    aw = {f"controller.{law}.antiwindup": True} if law != "lqr" else {}
    cfg = config_of("exp2-astw", None, law, {**extra, **aw, "sim.duration": 25.0})
    vec, sim = kernel_vectors(cfg)
    if "actuator.tau_max" in extra:
        assert np.any(sim.log[:, sim.columns.index("saturated")] != 0.0), "the limit never bound"
    got = replay(backends[law], cfg, vec)
    assert relative_errors(got, vec[:, 5]).max() <= DOUBLE_RTOL
