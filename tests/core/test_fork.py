"""Forking a run at a past step (issue 10 item 1): exact state, today's settings, exact replay."""

from __future__ import annotations

import io

import numpy as np
import pytest

from sim_core import ConfigError, Simulation, replay
from sim_core.config.presets import load_preset
from sim_core.engine.fork import fork, settings_now, truncate_document
from sim_core.engine.layout import L
from sim_core.io.logcsv import write_csv


def _csv(sim: Simulation) -> str:
    buf = io.StringIO()
    write_csv(sim.log, buf)
    return buf.getvalue()


def _testbed_run() -> Simulation:
    """exp1-astw on the testbed's sensors (quantisation and the inclinometer's noise): a gain
    change, then a button push whose 25 ms (about 4 steps of 6 ms) straddle step 502."""
    sim = Simulation(load_preset("exp1-astw").overrides, preset="exp1-astw")
    assert sim.config["sensors.mode"] == "testbed" and sim.config["sensors.inclinometer_noise"] > 0
    sim.step(300)
    sim.set({"controller.astw.mu": 0.05})
    sim.step(200)
    sim.push(force=6.0)
    sim.step(700)
    return sim


def test_a_fork_without_changes_continues_the_run_s_own_future_byte_for_byte() -> None:
    """Plant, controller (the adaptive k1), sensor filter, noise generator and a push half
    applied: all restored, so the fork's steps 502... are the original's, bit for bit."""
    sim = _testbed_run()
    k = 502
    assert sim.log[k, L["push_force"]] != 0.0 and sim.log[k + 10, L["push_force"]] == 0.0
    forked = fork(sim.replay_document(), k, settings_now(sim))
    assert forked.k == k and not [e for e in forked.events if e.step == k]  # nothing differs: no event
    forked.step(sim.k - k)
    assert forked.log.tobytes() == sim.log.tobytes()


def test_a_fork_continues_with_today_s_gain_and_drops_the_discarded_future() -> None:
    """Fork at step 400 of a run whose mu changed at 600 and that was pushed at 800: the fork
    runs mu's new value from 400 (a set event there), without the push; its first 400 rows are
    the original's; the same run built by hand agrees; its replay document repeats its CSV."""
    base = Simulation(load_preset("exp1-astw").overrides, preset="exp1-astw")
    base.step(300)
    base.set({"controller.astw.mu": 0.05})
    base.step(300)
    base.set({"controller.astw.mu": 0.2, "sim.dt": 0.004})  # sim.dt: pending until a reset
    base.step(200)
    base.push(force=6.0)
    base.step(400)
    forked = fork(base.replay_document(), 400, settings_now(base))
    ev = forked.events[-1]
    assert (ev.step, ev.kind) == (400, "set")
    assert ev.changes == {"controller.astw.mu": 0.2, "sim.dt": 0.004}
    assert forked.pending == {"sim.dt": 0.004}
    forked.step(800)
    assert forked.log[:400].tobytes() == base.log[:400].tobytes()
    assert not np.any(forked.log[400:, L["push_force"]])  # the push was the discarded future's
    by_hand = Simulation(load_preset("exp1-astw").overrides)
    by_hand.step(300)
    by_hand.set({"controller.astw.mu": 0.05})
    by_hand.step(100)
    by_hand.set({"controller.astw.mu": 0.2})
    by_hand.step(800)
    assert by_hand.log.tobytes() == forked.log.tobytes()
    again = replay(forked.replay_document())
    assert _csv(again) == _csv(forked)


def test_forking_at_step_0_and_at_the_end() -> None:
    sim = _testbed_run()
    at0 = fork(sim.replay_document(), 0, settings_now(sim))
    assert at0.k == 0 and at0.config["controller.astw.mu"] == sim.config["controller.astw.mu"]
    end = fork(sim.replay_document(), sim.k)
    assert end.log.tobytes() == sim.log.tobytes()


@pytest.mark.parametrize("step", [-1, 1201, 2.5, True, "3"])
def test_a_step_outside_the_run_is_refused_naming_it(step: object) -> None:
    sim = _testbed_run()
    with pytest.raises(ConfigError) as err:
        truncate_document(sim.replay_document(), step)  # type: ignore[arg-type]
    assert err.value.key == "step"
