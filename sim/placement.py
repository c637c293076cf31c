"""Where an obstacle "ahead of the robot" stands: one placement for the sim and the service."""

from __future__ import annotations

import math
from collections.abc import Sequence

from sim.params import RobotParams
from sim.planning import LegPlan
from sim.types import Disturbance, Obstacle, Rect


def half_extents(robot: RobotParams, heading: float, theta: float) -> tuple[float, float]:
    """Half extents [m] of the chassis (along, across) a direction of travel `heading`,
    the robot heading `theta` [rad]."""
    dc, ds = abs(math.cos(heading - theta)), abs(math.sin(heading - theta))
    return (
        robot.length_m / 2 * dc + robot.width_m / 2 * ds,
        robot.length_m / 2 * ds + robot.width_m / 2 * dc,
    )


def ahead_of_robot(
    robot: RobotParams,
    x: float,
    y: float,
    theta: float,
    legs: Sequence[LegPlan],
    leg_i: int | None,
    ahead_m: float,
    depth_m: float,
    offset_m: float = 0.0,
) -> tuple[float, float, float]:
    """Centre (x, y) [m] and yaw [rad] of an obstacle whose near face is `ahead_m` in front
    of the robot's front, `offset_m` to the left of its path.

    On a mission (`legs`, `leg_i` the 0-based current leg) the obstacle is on the route:
    the robot is projected onto its leg, and a distance past the leg's end carries into
    the next legs. Without one, it is along the robot's heading.
    """
    if not legs or leg_i is None:
        front, _ = half_extents(robot, theta, theta)
        d = front + ahead_m + depth_m / 2
        c, s = math.cos(theta), math.sin(theta)
        return x + d * c - offset_m * s, y + d * s + offset_m * c, theta
    j = max(0, min(leg_i, len(legs) - 1))
    lp = legs[j]
    c, s = math.cos(lp.heading_rad), math.sin(lp.heading_rad)
    along = c * (x - lp.start.x) + s * (y - lp.start.y)
    front, _ = half_extents(robot, lp.heading_rad, theta)
    centre = along + front + ahead_m + depth_m / 2
    while centre > lp.distance_m and j + 1 < len(legs):
        centre -= lp.distance_m
        j += 1
        lp = legs[j]
    c, s = math.cos(lp.heading_rad), math.sin(lp.heading_rad)
    return (
        lp.start.x + c * centre - s * offset_m,
        lp.start.y + s * centre + c * offset_m,
        lp.heading_rad,
    )


def disturbance_obstacle(
    robot: RobotParams,
    pose: Sequence[float],
    legs: Sequence[LegPlan],
    leg_i: int | None,
    owner: str,
    i: int,
    d: Disturbance,
    world_t_s: float,
) -> Obstacle:
    """Mission `owner`'s disturbance `i` as an obstacle from world time `world_t_s` [s]: at
    its point, or `ahead_m` in front of the robot at `pose` (x [m], y [m], theta [rad],
    ...) along its route (`ahead_of_robot`: into the next legs when the current one ends
    sooner)."""
    name = f"disturbance {i}"
    if d.ahead_m is None:
        assert d.x is not None and d.y is not None
        rect = Rect(d.x, d.y, d.depth_m, d.width_m, d.yaw_rad, "obstacle", name)
        return Obstacle(f"{owner}-d{i}", rect, world_t_s, d.lifetime_s, owner)
    cx, cy, yaw = ahead_of_robot(
        robot, pose[0], pose[1], pose[2], legs, leg_i, d.ahead_m, d.depth_m, d.offset_m
    )
    rect = Rect(cx, cy, d.depth_m, d.width_m, yaw, "obstacle", name)
    return Obstacle(f"{owner}-d{i}", rect, world_t_s, d.lifetime_s, owner)
