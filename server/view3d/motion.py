"""The pendulum's motion as drawn: a session's states against wall time, shown ``delay`` s late, as poses.

The view is drawn ``delay`` seconds of wall time behind the session, so that when a push is
triggered the mass can be seen swinging in for that long and hitting the body at the
instant the simulated push begins (a push is applied the moment it is requested).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from server.view3d.geometry import Geometry, config_number

WHEEL_SPEED_CAP = 0.45  # rad per displayed frame: faster wheels are drawn turning at this rate
PHI_RAISED = 0.75  # rad: the swinging mass's rod, raised and held, from hanging straight
MIN_CONTACT = 0.12  # s of wall time the contact is drawn at least, so that it is seen
# What a redraw must change to be sent (every update keeps viser's client drawing for 250 ms,
# on the page's main thread): angles in rad (3e-3 rad moves a point 0.5 m out by 1.5 mm, under
# a pixel of the 3D view; the wheel's marks, 0.14 m out, step by 5.6 mm at 4e-2 rad), the
# wheel's speed in rad/s (the label shows tenths), the torque as a fraction of the geometry's
# torque scale (the arc's length).
VISIBLE_ANGLE = 3e-3
VISIBLE_WHEEL = 4e-2
VISIBLE_SPEED = 0.1
VISIBLE_TAU = 0.04
# The torque and the wheel's speed are drawn as the eye sees them, low-pass filtered over
# DISPLAY_SMOOTH s of wall time: a testbed's sensor noise (a torque jumping by a tenth of its
# scale from one control step to the next) would otherwise redraw every frame and show nothing
# but flicker. At most DISPLAY_HZ poses a second go to a client (its frame renders at 30 fps).
DISPLAY_SMOOTH = 0.25
DISPLAY_HZ = 30.0


@dataclass(frozen=True)
class SceneInput:
    """What the scene reads from a session at each frame: the state and the configuration.

    ``t`` simulation time (s), ``theta1`` pendulum angle from the upright (rad), ``theta2``
    wheel angle relative to the body (rad), ``theta2_dot`` its rate (rad/s), ``tau`` motor
    torque (N m), ``config`` the session's resolved configuration.
    """

    t: float
    theta1: float
    theta2: float
    theta2_dot: float
    tau: float
    config: Mapping[str, Any]
    still: bool = False  # a moment of the past a paused page looks at (server/sessions/timeline.py): drawn as logged
    push_force: float = 0.0  # N, the push's force at t (drawn only when ``still``)
    preset: str | None = None  # the session's preset name (ghosts end when it changes)


def still_pose(inp: SceneInput, geom: Geometry) -> Pose:
    """The pose of a logged moment, drawn as it is (no delay, the swinging mass in contact
    while the logged push force is not zero)."""
    side = -1.0 if inp.push_force >= 0 else 1.0
    phi = Track.contact_angle(geom, inp.theta1, side) if inp.push_force else side * PHI_RAISED
    return Pose(inp.t, inp.theta1, inp.theta2, inp.theta2_dot, inp.tau, side, phi, inp.push_force)


Reader = Callable[[str], SceneInput | None]


@dataclass
class _Push:
    t: float  # simulation time the push begins, s
    force: float  # N
    duration: float  # s
    wall: float | None = None  # wall time the simulation reached t
    released: float | None = None  # displayed wall time after the impact when contact ended, s


@dataclass(frozen=True)
class Pose:
    """Everything one frame draws (angles in rad, force N, torque N m)."""

    t: float
    theta1: float
    wheel: float  # displayed wheel angle relative to the body
    wheel_speed: float
    tau: float
    hammer_side: float  # -1: the mass comes from -x (positive push), +1 from +x
    hammer_phi: float  # angle of the mass's rod from hanging straight, towards +x positive
    push_force: float  # drawn push force, 0: none

    def close_to(self, other: Pose | None, tau_eps: float = 1e-4) -> bool:
        """True when redrawing ``other`` as this pose would change nothing visible
        (:data:`VISIBLE_ANGLE`, :data:`VISIBLE_SPEED`; torques within ``tau_eps`` N m)."""
        if other is None:
            return False
        return (
            abs(self.theta1 - other.theta1) < VISIBLE_ANGLE
            and abs(self.wheel - other.wheel) < VISIBLE_WHEEL
            and abs(self.tau - other.tau) < tau_eps
            and abs(self.hammer_phi - other.hammer_phi) < VISIBLE_ANGLE
            and self.hammer_side == other.hammer_side
            and self.push_force == other.push_force
            and abs(self.wheel_speed - other.wheel_speed) < VISIBLE_SPEED
        )


@dataclass
class Redraws:
    """When a client's scene is sent a pose: when it differs visibly from the last one sent
    (:meth:`Pose.close_to`, the torque within VISIBLE_TAU of the torque scale) and at least
    1 / DISPLAY_HZ s of wall time after it."""

    last: Pose | None = None
    sent_at: float = -math.inf  # wall time of the last pose sent, s

    def due(self, pose: Pose, now: float, geom: Geometry) -> bool:
        """Whether to send ``pose`` at wall time ``now`` (s); if so, it counts as sent."""
        if now - self.sent_at < 1.0 / DISPLAY_HZ - 1e-9:
            return False
        if pose.close_to(self.last, tau_eps=VISIBLE_TAU * geom.torque_scale):
            return False
        self.last, self.sent_at = pose, now
        return True


@dataclass
class Track:
    """A session's recent states against wall time, to draw them ``delay`` s late."""

    delay: float
    samples: deque[tuple[float, float, float, float, float, float]] = field(default_factory=lambda: deque(maxlen=1024))
    pushes: list[_Push] = field(default_factory=list)
    last_push_t: float | None = None
    wheel_shown: float = 0.0
    wheel_prev: float | None = None
    swing_in: float = 0.25  # s of wall time the mass takes to swing in
    swing_back: float = 1.2  # s of wall time it takes to swing back up
    shown_at: float | None = None  # wall time of the last pose, s
    tau_shown: float = 0.0  # the torque drawn, N m (low-pass filtered: DISPLAY_SMOOTH)
    speed_shown: float = 0.0  # the wheel's speed written, rad/s (the same)

    def observe(self, now: float, inp: SceneInput) -> None:
        """Record the session's state at wall time ``now`` (s, monotonic)."""
        if self.samples and inp.t < self.samples[-1][1] - 1e-9:
            # reset: the log restarted (or was forked at a past step)
            self.samples.clear()
            self.pushes.clear()
            self.last_push_t = None
            self.wheel_prev = None
            self.wheel_shown = 0.0
            self.shown_at = None
        push_t = config_number(inp.config, "push.t", math.inf)
        if not self.samples and push_t + config_number(inp.config, "push.duration", 0.0) < inp.t:
            self.last_push_t = push_t  # over before this track began (a fork after a push): not drawn again
        if math.isfinite(push_t) and push_t != self.last_push_t:
            self.last_push_t = push_t
            self.pushes.append(
                _Push(
                    push_t,
                    config_number(inp.config, "push.force", 0.0),
                    max(1e-4, config_number(inp.config, "push.duration", 0.025)),
                )
            )
            del self.pushes[:-4]
        prev = self.samples[-1] if self.samples else None
        self.samples.append((now, inp.t, inp.theta1, inp.theta2, inp.tau, inp.theta2_dot))
        for p in self.pushes:
            if p.wall is None and inp.t >= p.t:
                if prev is not None and prev[1] < p.t and inp.t > prev[1]:
                    p.wall = prev[0] + (p.t - prev[1]) / (inp.t - prev[1]) * (now - prev[0])
                else:
                    p.wall = now
        # forget what can no longer be drawn
        horizon = now - self.delay - 1.0
        while len(self.samples) > 2 and self.samples[1][0] < horizon:
            self.samples.popleft()

    def state_at(self, wall: float) -> tuple[float, float, float, float, float]:
        """(t, theta1, theta2, tau, theta2_dot) at wall time ``wall``, linearly interpolated."""
        s = self.samples
        if not s:
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        if wall <= s[0][0]:
            return s[0][1:]
        if wall >= s[-1][0]:
            return s[-1][1:]
        walls = [x[0] for x in s]
        i = bisect.bisect_right(walls, wall)
        a, b = s[i - 1], s[i]
        f = (wall - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 1.0
        return (
            a[1] + f * (b[1] - a[1]),
            a[2] + f * (b[2] - a[2]),
            a[3] + f * (b[3] - a[3]),
            a[4] + f * (b[4] - a[4]),
            a[5] + f * (b[5] - a[5]),
        )

    def pose(self, now: float, geom: Geometry) -> Pose:
        """The frame to draw at wall time ``now``."""
        wall = now - self.delay
        t, th1, th2, tau, th2d = self.state_at(wall)
        # wheel: true angle, but never more than WHEEL_SPEED_CAP per frame, so that the marks
        # are seen turning the right way at any speed instead of strobing
        if self.wheel_prev is None:
            self.wheel_shown = th2
        else:
            d = th2 - self.wheel_prev
            self.wheel_shown += max(-WHEEL_SPEED_CAP, min(WHEEL_SPEED_CAP, d))
        self.wheel_prev = th2
        tau, th2d = self.smoothed(now, tau, th2d)
        side = -1.0
        amount = 0.0  # 0: raised, 1: in contact with the body
        force = 0.0
        for p in self.pushes:
            if p.wall is None:
                continue
            side = -1.0 if p.force >= 0 else 1.0
            u = wall - p.wall  # displayed wall time since the impact, s
            if u < -self.swing_in:
                continue
            if u < 0:
                s = (u + self.swing_in) / self.swing_in
                amount = max(amount, 1.0 - math.cos(0.5 * math.pi * s))  # released from rest
            elif p.released is None and (t <= p.t + p.duration or u < MIN_CONTACT):
                amount = 1.0
                force = p.force
            else:
                if p.released is None:
                    p.released = u
                v = (u - p.released) / self.swing_back
                if v < 1.0:
                    amount = max(amount, 0.5 * (1.0 + math.cos(math.pi * v)))  # swings back up
        phi_contact = self.contact_angle(geom, th1, side)
        phi_raised = side * PHI_RAISED
        phi = phi_raised + amount * (phi_contact - phi_raised)
        return Pose(t, th1, self.wheel_shown, th2d, tau, side, phi, force)

    def smoothed(self, now: float, tau: float, speed: float) -> tuple[float, float]:
        """The torque (N m) and the wheel's speed (rad/s) to draw at wall time ``now``: first
        order low-pass filters of time constant DISPLAY_SMOOTH s (the first pose: as they are)."""
        if self.shown_at is None or now <= self.shown_at:
            keep = 0.0 if self.shown_at is None else 1.0
        else:
            keep = math.exp(-(now - self.shown_at) / DISPLAY_SMOOTH)
        self.shown_at = now if self.shown_at is None else max(now, self.shown_at)
        self.tau_shown = keep * self.tau_shown + (1.0 - keep) * tau
        self.speed_shown = keep * self.speed_shown + (1.0 - keep) * speed
        return self.tau_shown, self.speed_shown

    @staticmethod
    def contact_angle(geom: Geometry, theta1: float, side: float) -> float:
        """Rod angle at which the mass touches the body at the push height (rad)."""
        h = geom.push_height
        # contact point on the body's face towards the mass, pivot-relative (x, z)
        cx = h * math.sin(theta1) + side * (geom.body_w / 2 + geom.bob_r) * math.cos(theta1)
        cz = h * math.cos(theta1) - side * (geom.body_w / 2 + geom.bob_r) * math.sin(theta1)
        hx = side * geom.hammer_x
        hz = h + geom.hammer_len
        return math.atan2(cx - hx, hz - cz)
