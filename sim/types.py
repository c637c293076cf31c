"""The value types every part of ontime exchanges: poses, waypoints, missions, obstacles."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from sim.pickling import fast_state

Policy = Literal["asap", "deadline"]
"""How a late robot recovers: `asap` catches up as early as it can, then follows the
original plan again (the paper's); `deadline` ends the current leg exactly at its planned
end with the lowest peak speed that does it."""

Mode = Literal[
    "idle", "following", "recovering", "stopping", "waiting", "bypassing", "yielding", "done"
]
"""What the navigator is doing (`sim.navigator.NavState`, and `idle` without a mission):
`following` the planned profile, `recovering` on a re-planned (max-limit) profile,
`stopping` for an obstacle ahead, `waiting` for it to leave, `bypassing` it in straight
lines, `done` at the last waypoint."""

Action = Literal["bypass_left", "bypass_right", "wait", "yield"]


@fast_state
@dataclass(frozen=True, slots=True)
class Pose:
    """A planar pose in the fab's world frame."""

    x: float  # [m]
    y: float  # [m]
    theta: float = 0.0  # [rad] heading of the robot's x axis from the world x axis


@fast_state
@dataclass(frozen=True, slots=True)
class Waypoint:
    """A point the robot must reach, at rest, at the end of a leg of planned duration."""

    x: float  # [m]
    y: float  # [m]
    theta: float  # [rad]
    duration_s: float  # [s] planned duration of the leg that ends here


@fast_state
@dataclass(frozen=True, slots=True)
class Disturbance:
    """An obstacle that steps in during a mission (at `at_s`, or once the robot has come
    `at_m` along its route): at a place, or ahead of the robot.

    With `ahead_m` the obstacle is centred on the robot's path, `ahead_m` metres ahead of
    the robot's front along the path (shifted `offset_m` to the left of it); otherwise it
    stands at (`x`, `y`), its depth along `yaw_rad`.
    """

    at_s: float  # [s] since mission start
    width_m: float  # [m] across the path
    depth_m: float  # [m] along the path
    lifetime_s: float | None = None  # [s] from its appearance; None: until removed
    ahead_m: float | None = None  # [m]
    offset_m: float = 0.0  # [m] lateral shift to the left of the path, with ahead_m
    x: float | None = None  # [m]
    y: float | None = None  # [m]
    yaw_rad: float = 0.0  # [rad] orientation of its depth axis, with x and y
    at_m: float | None = None
    """[m] with ahead_m: it steps in once the robot has also come this far along its route
    (the legs' lengths summed; at_s is then the earliest time): an obstacle of a place
    rather than of a moment, as the forecast's obstacle model has them."""


START_TOL_M = 0.1
"""[m] a mission starts where the robot stands, to this much: the start a caller gives, the
pose a plan was made from (reused only that near), the robot's when it begins."""


@fast_state
@dataclass(frozen=True, slots=True)
class MissionSpec:
    """A transport mission: the same shape as `POST /missions` and `ontime simulate`."""

    start: Pose
    waypoints: tuple[Waypoint, ...]
    policy: Policy = "asap"
    disturbances: tuple[Disturbance, ...] = ()


@fast_state
@dataclass(frozen=True, slots=True)
class Rect:
    """An oriented rectangle on the floor: a piece of equipment, a wall or an obstacle."""

    cx: float  # [m] centre, world frame
    cy: float  # [m]
    length_m: float  # [m] extent along its own x axis
    width_m: float  # [m] extent along its own y axis
    yaw: float = 0.0  # [rad] its x axis from the world x axis
    kind: str = "equipment"
    name: str = ""

    def corners(self) -> tuple[tuple[float, float], ...]:
        """The four corners, counter-clockwise, world frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hl, hw = self.length_m / 2, self.width_m / 2
        return tuple(
            (self.cx + c * u - s * v, self.cy + s * u + c * v)
            for u, v in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))
        )

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) lies inside the rectangle grown by `margin` on every side."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = x - self.cx, y - self.cy
        u, v = c * dx + s * dy, -s * dx + c * dy
        return abs(u) <= self.length_m / 2 + margin and abs(v) <= self.width_m / 2 + margin


@fast_state
@dataclass(frozen=True, slots=True)
class Obstacle:
    """A dynamic obstacle in the shared world, as every robot's lasers see it."""

    id: str
    rect: Rect
    appeared_s: float  # [s] world sim time
    lifetime_s: float | None = None  # [s]; None: until an operator removes it
    owner: str | None = None
    """The mission whose scripted disturbance this is: only that mission's robot meets it
    (a scenario replayed in a live fleet must not block the others). None: everyone's."""

    def seen_by(self, mission_id: str | None) -> bool:
        return self.owner is None or self.owner == mission_id

    def alive(self, t_s: float) -> bool:
        return t_s >= self.appeared_s and (
            self.lifetime_s is None or t_s < self.appeared_s + self.lifetime_s
        )
