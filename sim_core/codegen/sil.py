"""Software in the loop: the session's controller run from its exported, compiled C module.

Registered with the engine as ``controller.backend = "c"`` (``sim_core/engine/backends.py``).
The plant, sensors, actuator and log are the kernel's: before each control step the C
module's ``iwip_controller_step`` is called on the measurement the kernel is about to take,
and its output is handed to the kernel through the ``external`` controller slot.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from sim_core.codegen.build import load
from sim_core.codegen.cmodule import DIAG_FIELDS, EXPORTABLE, CModule, generate
from sim_core.codegen.translate import CodegenError
from sim_core.config.schema import ConfigError
from sim_core.config.values import pack, resolve
from sim_core.controllers import CONTROLLERS
from sim_core.controllers.external import ID as EXTERNAL_ID
from sim_core.engine import layout as Lo
from sim_core.engine.backends import register
from sim_core.engine.kernel import run_steps
from sim_core.engine.simulation import Simulation
from sim_core.model.sensors import measure


def check_exportable(cfg: Mapping[str, Any]) -> None:
    """Raise :class:`ConfigError` on ``controller.backend`` if ``c`` cannot run this configuration."""
    if cfg["controller.backend"] != "c":
        return
    if cfg["controller.name"] not in EXPORTABLE:
        raise ConfigError("controller.backend", f"controller {cfg['controller.name']!r} has no C export")
    try:
        from sim_core.codegen.build import compiler

        compiler()
    except CodegenError as exc:
        raise ConfigError("controller.backend", str(exc)) from None


class CBackend:
    """The compiled module of a configuration's law, with its gains and state kept in step.

    One module per law, system and real type (built from their defaults, cached by its text);
    the configuration's numbers are written through the module's struct after ``init``.
    """

    def __init__(self, cfg: Mapping[str, Any], p: np.ndarray, real: str = "double") -> None:
        check_exportable(cfg)
        self.name = cfg["controller.name"]
        module = generate(resolve({"controller.name": self.name, "system.name": cfg["system.name"]}), real=real)
        self.ctrl = load(module)
        self.reset(cfg, p)

    @classmethod
    def from_module(cls, module: CModule, cfg: Mapping[str, Any], p: np.ndarray) -> CBackend:
        """A backend on an already generated module (the export's float build, a test's variant)."""
        self = cls.__new__(cls)
        self.name = module.controller
        self.ctrl = load(module)
        self.reset(cfg, p)
        return self

    def reset(self, cfg: Mapping[str, Any], p: np.ndarray) -> None:
        """``init``, then the configuration's gains and state at t = 0."""
        self.ctrl.init()
        self.load_params(p)
        c0 = CONTROLLERS[self.name].initial_state(dict(cfg))
        for f in self.ctrl.module.state:
            self.ctrl.set_state(f.name, float(c0[f.slot]))

    def load_params(self, p: np.ndarray) -> None:
        """Write every gain of the packed parameters ``p`` through the module's setters."""
        for f in self.ctrl.module.gains:
            self.ctrl.set_gain(f.name, float(p[f.slot]))
        self._p_ext = p.copy()
        self._p_ext[Lo.P_CTRL] = float(EXTERNAL_ID)

    def run_steps(
        self, p: np.ndarray, x: np.ndarray, c: np.ndarray, s: np.ndarray, rng: np.ndarray, k0: int, n: int, log: Any
    ) -> tuple[int, int]:
        """:func:`sim_core.engine.kernel.run_steps` with the controller from the C module."""
        ctrl = self.ctrl
        view = ctrl.values
        i_diag = ctrl.fields.index(f"d_{DIAG_FIELDS[0]}")
        i_out = ctrl.fields.index("output")
        p_ext = self._p_ext
        dt = float(p[Lo.P_DT])
        m = np.empty(4)
        for i in range(n):
            measure(p, x, s.copy(), rng.copy(), dt, m)  # the sample the kernel is about to take
            ctrl.step(m)
            p_ext[Lo.P_C0] = view[i_out]
            p_ext[Lo.P_C0 + 1 : Lo.P_C0 + 1 + Lo.N_D] = view[i_diag : i_diag + Lo.N_D]
            _done, status = run_steps(p_ext, x, c, s, rng, k0 + i, 1, log[i : i + 1])
            if log[i, Lo.L_M_TH1] != m[0] and not (np.isnan(m[0]) and np.isnan(log[i, Lo.L_M_TH1])):
                raise RuntimeError("software in the loop: the kernel sampled another measurement than the C module's")
            if status != Lo.STATUS_OK:
                return i + 1, status
        return n, Lo.STATUS_OK


def run_closed_loop(module: CModule, cfg: Mapping[str, Any], duration: float | None = None) -> Simulation:
    """A headless run of ``cfg`` with ``module`` (e.g. a float build) as the controller."""

    sim = Simulation({**cfg, "controller.backend": "kernel"})
    sim.use_backend("c", CBackend.from_module(module, sim.config, pack(sim.config)))
    sim.run(duration)
    return sim


register("c", check_exportable, CBackend)
