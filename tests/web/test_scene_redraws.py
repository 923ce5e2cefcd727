"""3D that does not cost the plots (issue 30, point 5): the scene sends a pose only when the
drawing changes visibly, at most at the display rate, so that a balanced pendulum on the
testbed's noisy sensors draws next to nothing, while a pushed one still moves smoothly."""

from __future__ import annotations

from typing import Any

import numpy as np

from server.view3d.geometry import Geometry
from server.view3d.motion import DISPLAY_HZ, Redraws, SceneInput, Track
from sim_core.config.presets import load_preset
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import Simulation

SCENE_HZ = 60.0  # the scene's frame loop (server/api/web_mount.py SCENE_HZ)


def _log(preset: str, seconds: float, push_at: float | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    sim = Simulation(load_preset(preset).overrides, preset=preset)
    steps = round(seconds / sim.dt)
    if push_at is None:
        sim.step(steps)
    else:
        first = round(push_at / sim.dt)
        sim.step(first)
        sim.push(force=8.0)
        sim.step(steps - first)
    return np.array(sim.log), dict(sim.config)


def _sends(log: np.ndarray, cfg: dict[str, Any], t0: float, t1: float) -> list[float]:
    """The wall times (s, speed 1) at which the scene sends a pose between t0 and t1, its
    frames at SCENE_HZ reading the session's newest row as the scene does."""
    geom = Geometry.from_config(cfg)
    track, redraws = Track(0.0, swing_in=0.0), Redraws()
    t = log[:, Lo.L["t"]]
    sent = []
    for now in np.arange(t0, t1, 1.0 / SCENE_HZ):
        k = int(np.searchsorted(t, now, side="right")) - 1
        row = log[k]
        inp = SceneInput(
            t=float(row[Lo.L["t"]]),
            theta1=float(row[Lo.L["theta1"]]),
            theta2=float(row[Lo.L["theta2"]]),
            theta2_dot=float(row[Lo.L["theta2_dot"]]),
            tau=float(row[Lo.L["tau"]]),
            config=cfg,
        )
        track.observe(float(now), inp)
        if redraws.due(track.pose(float(now), geom), float(now), geom):
            sent.append(float(now))
    return sent


def test_a_balanced_pendulum_on_noisy_sensors_draws_next_to_nothing() -> None:
    """exp1-stw (the testbed's noisy sensors: a torque noise of about 0.17 N m, over a tenth
    of the arc's scale) balanced from t = 2 s: the torque is drawn filtered and the wheel's
    jiggle (its speed wanders by 0.7 rad/s) in visible steps, so at most a quarter of the
    scene's frames send a pose, against every frame (60/s) before."""
    log, cfg = _log("exp1-stw", 12.0)
    tau = log[log[:, Lo.L["t"]] >= 2.0, Lo.L["tau"]]
    assert tau.std() > 0.05 * Geometry.from_config(cfg).torque_scale  # the noise is there
    sent = _sends(log, cfg, 2.0, 12.0)
    assert len(sent) / 10.0 <= SCENE_HZ / 4, f"{len(sent) / 10.0:.1f} poses/s"


def test_a_pushed_pendulum_moves_at_the_display_rate_and_never_faster() -> None:
    log, cfg = _log("exp1-stw", 6.0, push_at=3.0)
    sent = _sends(log, cfg, 2.0, 6.0)
    gaps = np.diff(sent)
    assert gaps.min() >= 1.0 / DISPLAY_HZ - 1e-9, gaps.min()
    moving = [s for s in sent if 3.0 <= s <= 3.5]  # the swing after the push: drawn smoothly
    assert len(moving) >= 0.6 * DISPLAY_HZ * 0.5, len(moving)
