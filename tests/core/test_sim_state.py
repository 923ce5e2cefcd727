"""A run continued from its captured state (sim_core/engine/snapshot.py) is the uninterrupted run, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from sim_core import ConfigError, Simulation
from sim_core.config.presets import load_preset
from sim_core.engine.fork import fork, settings_now, truncate_document
from sim_core.engine.simulation import resume
from sim_core.engine.snapshot import SimState, StateFormatError, fits


def _noisy_run() -> Simulation:
    """exp1-astw on the testbed's sensors (the inclinometer's noise: the RNG), at step 0."""
    sim = Simulation(load_preset("exp1-astw").overrides, preset="exp1-astw")
    assert sim.config["sensors.mode"] == "testbed" and sim.config["sensors.inclinometer_noise"] > 0
    return sim


def _first_part(sim: Simulation) -> None:
    """A live gain change, a parameter change left pending (sim.dt: not live), and a button
    push whose 25 ms (about 4 steps of 6 ms) are still in progress at step 502."""
    sim.step(300)
    sim.set({"controller.astw.mu": 0.05, "sim.dt": 0.004})
    sim.step(200)
    sim.push(force=6.0)
    sim.step(2)


def _second_part(sim: Simulation) -> None:
    sim.step(150)
    sim.set({"controller.astw.eta": 3.0})
    sim.step(400)


def _bits(rows: np.ndarray) -> bytes:
    return np.ascontiguousarray(rows).tobytes()


def test_a_run_continued_from_its_stored_state_in_a_fresh_simulation_is_the_uninterrupted_run() -> None:
    whole = _noisy_run()
    _first_part(whole)
    state = whole.capture_state()
    assert state is not None and state.step == 502 and state.pending == {"sim.dt": 0.004}
    assert state.before_push  # the one-off push still to give back
    assert whole.log[-1, whole.columns.index("push_force")] != 0.0  # the push in progress
    record = state.encode()
    _second_part(whole)

    continued = resume(truncate_document(whole.replay_document(), 502), SimState.decode(record))
    assert continued.k == 502 and continued.log_start == 502
    _second_part(continued)
    assert _bits(continued.log) == _bits(whole.log_rows(502, whole.k))
    assert continued.replay_document() == whole.replay_document()
    assert continued.pending == whole.pending and continued.config == whole.config
    for name in ("x", "c", "s", "rng"):
        assert getattr(continued, name).tobytes() == getattr(whole, name).tobytes()


def test_events_at_the_state_s_own_step_after_it_was_taken_are_applied_on_resume() -> None:
    """A paused run takes a change at the step of its state: the state holds the events before it only."""
    whole = _noisy_run()
    whole.step(200)
    state = whole.capture_state()
    assert state is not None
    whole.set({"controller.astw.mu": 0.07})
    whole.step(300)
    continued = resume(whole.replay_document(), state)
    assert continued.k == whole.k
    assert _bits(continued.log) == _bits(whole.log_rows(200, whole.k))


def test_a_fork_from_a_state_equals_the_fork_re_simulated_from_t0() -> None:
    base = _noisy_run()
    _first_part(base)
    state = base.capture_state()
    assert state is not None
    _second_part(base)
    doc = base.replay_document()
    for k in (502, 700):
        replayed = fork(doc, k, settings_now(base))
        quick = fork(doc, k, settings_now(base), state=state)
        assert quick.log_start == 502
        assert quick.replay_document() == replayed.replay_document()
        replayed.step(300)
        quick.step(300)
        assert _bits(quick.log) == _bits(replayed.log_rows(502, replayed.k))


def test_a_state_that_does_not_fit_is_refused_and_a_damaged_record_is_not_read() -> None:
    sim = _noisy_run()
    _first_part(sim)
    state = sim.capture_state()
    assert state is not None
    assert not fits(state, [300, 500], 400)  # beyond the run's steps
    assert not fits(state, [300], 600)  # holds an event the run does not have
    assert not fits(state, [300, 500, 501], 600)  # an event the state lacks comes before its step
    assert fits(state, [300, 500, 502], 600)
    with pytest.raises(ConfigError):
        resume({**sim.replay_document(), "steps": 400}, state)
    record = state.encode()
    for bad in (record[:-3], b"XXXX" + record[4:], record + b"\0" * 8, b""):
        with pytest.raises(StateFormatError):
            SimState.decode(bad)


def test_no_state_of_a_diverged_run() -> None:
    sim = Simulation({"init.theta1": 0.5, "controller.name": "none", "sim.theta1_limit": 0.6})
    sim.step(10_000)
    assert sim.diverged and sim.capture_state() is None
