"""Where a robot, a mission and an obstacle may be: inside the map, apart, within the horizon."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from service.errors import FieldError, field_error
from service.fleet.state import RobotState
from service.schemas import QUEUE_HORIZON_DAYS
from sim.params import RobotParams
from sim.types import Pose, Rect

if TYPE_CHECKING:
    from sim.fabmap import FabMap

# [m] closest two robot centres may be: the chassis diagonal, so that two footprints
# never overlap whatever their headings (0.97 m for the 0.80 x 0.55 m chassis)
ROBOT_CLEARANCE_M = math.hypot(RobotParams().length_m, RobotParams().width_m)


def outside_map_error(
    fab_map: FabMap, loc: tuple[str | int, ...], x: float, y: float, value: object
) -> FieldError | None:
    """A 422 error for a point outside the map's bounds, naming them; None if inside."""
    xmin, ymin, xmax, ymax = fab_map.bounds
    if xmin <= x <= xmax and ymin <= y <= ymax:
        return None
    return field_error(
        loc,
        f"({x:g}, {y:g}) is outside the map {fab_map.name!r}, whose bounds "
        f"are x in [{xmin:g}, {xmax:g}] m and y in [{ymin:g}, {ymax:g}] m.",
        value,
        "outside_map",
    )


def off_floor_error(
    fab_map: FabMap, loc: tuple[str | int, ...], x: float, y: float, value: object
) -> FieldError | None:
    """A 422 error for a point outside the map's bounds or inside one of its fixtures (the
    equipment and walls), naming them; None if it is on the free floor."""
    outside = outside_map_error(fab_map, loc, x, y, value)
    if outside is not None:
        return outside
    for fixture in fab_map.fixtures:
        if fixture.contains(x, y):
            named = f" ({fixture.kind} {fixture.name!r})" if fixture.name else ""
            return field_error(
                loc,
                f"({x:g}, {y:g}) is inside a fixture of the map {fab_map.name!r}{named}.",
                value,
                "not_free",
            )
    return None


def robot_in_the_way(robots: Iterable[RobotState], pose: Pose) -> RobotState | None:
    """A robot whose centre is within ROBOT_CLEARANCE_M of `pose`, if any."""
    for r in robots:
        if math.hypot(r.pose.x - pose.x, r.pose.y - pose.y) < ROBOT_CLEARANCE_M:
            return r
    return None


def queue_horizon_error(end_unix: float, now_unix: float) -> FieldError | None:
    """A 422 error when a mission would end (wall time, after its robot's queue) past the
    queue horizon; None when it ends within it."""
    ahead_days = (end_unix - now_unix) / 86400.0
    if ahead_days <= QUEUE_HORIZON_DAYS:
        return None
    return field_error(
        ("body", "waypoints"),
        f"the mission would end {ahead_days:.0f} days from now, after its robot's queue "
        f"and at this world speed; a robot's queue must end within {QUEUE_HORIZON_DAYS} "
        "days: shorten the legs, or wait for the queue to shorten.",
        None,
        "queue_too_long",
    )


def _rect_distance_m(rect: Rect, x: float, y: float) -> float:
    """[m] from (x, y) to the rectangle (0 inside it)."""
    c, s = math.cos(rect.yaw), math.sin(rect.yaw)
    dx, dy = x - rect.cx, y - rect.cy
    u, v = c * dx + s * dy, -s * dx + c * dy
    return math.hypot(max(abs(u) - rect.length_m / 2, 0.0), max(abs(v) - rect.width_m / 2, 0.0))


def nearest_fixture(fab_map: FabMap, x: float, y: float) -> str | None:
    """The map zone of a point: the name of the fixture nearest to it (None on a map
    without fixtures)."""
    best = min(fab_map.fixtures, key=lambda f: _rect_distance_m(f, x, y), default=None)
    return None if best is None else best.name or best.kind


def nearest_rect(
    rects: Iterable[tuple[str, Rect]], x: float, y: float, within_m: float
) -> str | None:
    """The id of the rectangle nearest to (x, y), if one is within `within_m`."""
    best: tuple[float, str] | None = None
    for rid, rect in rects:
        d = _rect_distance_m(rect, x, y)
        if d <= within_m and (best is None or d < best[0]):
            best = (d, rid)
    return None if best is None else best[1]


# The components whose x and y the service checks against the map's bounds (a 422 naming
# them), and so the OpenAPI schema bounds them too.
BOUNDED_POINTS = ("PoseIn", "WaypointIn", "DisturbanceIn", "ObstacleCreate")


def document_bounds(schema: dict[str, Any], fab_map: FabMap) -> dict[str, Any]:
    """Write the map's bounds into an OpenAPI schema (in place): every x and y that the
    service checks against them gets them as its minimum and maximum."""
    xmin, ymin, xmax, ymax = fab_map.bounds
    components = schema.get("components", {}).get("schemas", {})
    for name in BOUNDED_POINTS:
        props = components.get(name, {}).get("properties", {})
        for axis, low, high in (("x", xmin, xmax), ("y", ymin, ymax)):
            prop = props.get(axis)
            if prop is None:
                continue
            for branch in prop.get("anyOf", [prop]):
                if branch.get("type") == "number":
                    branch["minimum"], branch["maximum"] = low, high
            prop["description"] = (prop.get("description", "") + "; ").lstrip(
                "; "
            ) + f"on the map {fab_map.name!r}: from {low:g} to {high:g}"
    return schema
