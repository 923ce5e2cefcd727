"""The TORA's and the Acrobot's linear analysis (sim_core/analysis/class_one.py) against closed forms and runs."""

from __future__ import annotations

import numpy as np
import pytest

from iwip_lab.cli.main import main
from sim_core.analysis.class_one import analyse_system
from sim_core.config.presets import load_preset
from sim_core.systems import get_system
from sim_core.systems.tora import Tora


def _sorted(zs: tuple[complex, ...]) -> list[complex]:
    return sorted(zs, key=lambda z: (round(z.real, 6), round(z.imag, 6)))


def test_tora_sliding_poles_are_the_zero_dynamics_closed_form() -> None:
    """Nominal: the sliding mode's poles are -1/alpha1 (reaching) and the roots of the zero
    dynamics' cubic a3 s^3 + a2 s^2 + a1 s + a0 (Tora.zero_dynamics_coefficients, docs/systems.md)."""
    a = analyse_system(load_preset("tora-rtac").config())
    tora = Tora()
    want = [complex(-50.0), *(complex(z) for z in np.roots(tora.zero_dynamics_coefficients()))]
    got = _sorted(a.closed_loop)
    for g, w in zip(got, _sorted(tuple(want)), strict=True):
        assert abs(g - w) <= 1e-4 * max(1.0, abs(w))
    assert a.stable and a.me_delta == 0.0 and a.me_margin == pytest.approx(0.02 / 10.0)


@pytest.mark.parametrize(("factor", "stable"), [(0.8, True), (1.2, False)])
def test_tora_margin_verdict_matches_the_closed_form_and_the_runs(factor: float, stable: bool) -> None:
    """c Delta(m e) < alpha1: the analysis' verdict at 0.8x and 1.2x of the margin (the runs on
    both sides are tests/core/test_class_one_kernel.py's test_tora_margin_on_both_sides)."""
    tora = get_system("tora")
    me = tora.params.m * tora.params.e
    dparam = -100.0 * factor * 0.002 / me
    cfg = load_preset("tora-rtac").config(
        {"uncertainty.param": "tora.e", "uncertainty.target": "model", "uncertainty.dparam": dparam}
    )
    a = analyse_system(cfg)
    assert a.me_delta == pytest.approx(factor * 0.002, rel=1e-9)
    assert a.stable is stable


def test_acrobot_open_loop_is_a_saddle_and_the_design_stabilises_it_locally() -> None:
    a = analyse_system(load_preset("acrobot-spong").config())
    assert sum(z.real > 0 for z in a.open_loop) >= 1  # the upright is unstable open loop
    want = _sorted(get_system("acrobot").zero_dynamics_poles())  # -1/alpha1 and the core's closed form
    got = _sorted(a.closed_loop)
    assert sum(abs(g + 20.0) < 2e-3 for g in got) == 2  # -1/alpha1: the reaching pole and the zero dynamics' own
    for w in want:
        assert min(abs(g - w) for g in got) <= 1e-4 * max(1.0, abs(w))
    assert a.stable and "local" in a.note


def test_analyze_command_prints_the_system_analysis(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["analyze", "--preset", "acrobot-spong", "--set", "controller.name=lqr"]) == 0
    out = capsys.readouterr().out
    assert "system acrobot, controller lqr" in out and "verdict: STABLE" in out
