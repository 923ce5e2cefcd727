"""The 3D scene at a view time (issue 10 item 1): a logged moment drawn as it is; a fork does not replay an old push."""

from __future__ import annotations

import pytest

from server.view3d.geometry import Geometry
from server.view3d.motion import PHI_RAISED, SceneInput, Track, still_pose
from sim_core import resolve


def _config(**over: object) -> dict[str, object]:
    return resolve({"init.theta1": 0.0, **over})


def test_a_still_moment_is_drawn_as_logged_with_the_mass_on_the_body_during_a_push() -> None:
    cfg = _config()
    geom = Geometry.from_config(cfg)
    quiet = still_pose(SceneInput(2.0, 0.3, 1.5, -4.0, 0.2, cfg, still=True, push_force=0.0), geom)
    assert (quiet.t, quiet.theta1, quiet.wheel, quiet.wheel_speed, quiet.tau) == (2.0, 0.3, 1.5, -4.0, 0.2)
    assert quiet.hammer_phi == -PHI_RAISED and quiet.push_force == 0.0  # raised, on its side (-x)
    hit = still_pose(SceneInput(2.0, 0.3, 1.5, -4.0, 0.2, cfg, still=True, push_force=6.5), geom)
    assert hit.push_force == 6.5
    assert hit.hammer_phi == pytest.approx(Track.contact_angle(geom, 0.3, -1.0))


def test_a_track_begun_after_a_push_ended_does_not_draw_it_but_draws_the_next() -> None:
    """A fork 4 s after a push keeps ``push.t`` in its configuration: the restarted track must
    not swing the mass for it; a push still to come is drawn as usual."""
    track = Track(0.0)
    track.observe(0.0, SceneInput(5.0, 0.0, 0.0, 0.0, 0.0, _config(**{"push.t": 1.0, "push.force": 8.0})))
    assert track.pushes == []
    later = _config(**{"push.t": 5.5, "push.force": 8.0})
    track.observe(0.1, SceneInput(5.1, 0.0, 0.0, 0.0, 0.0, later))
    assert [p.t for p in track.pushes] == [5.5]
