"""Where an obstacle "ahead of the robot" stands: one placement for the sim and the service."""

from __future__ import annotations

import math
from collections.abc import Sequence

from sim.params import RobotParams
from sim.planning import LegPlan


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
