"""What one scan's unexplained hits say about the way: an obstacle ahead, its extent, room."""

from __future__ import annotations

import math

import numpy as np

from sim.control import Line
from sim.fabmap import FabMap
from sim.geometry import FloatArray
from sim.lasers import lateral_clearance
from sim.params import NavParams
from sim.planning import LegPlan
from sim.sensors import Hits
from sim.shared import robot_of
from sim.types import Action

ASSUMED_DEPTH_M = 1.5  # [m] depth of an obstacle assumed for the map check before its side is seen
MAX_BYPASS_DEPTH_M = 5.0  # [m] hits farther behind the near face belong to something else

LegPoints = tuple[FloatArray, FloatArray]
"""Hit points in a leg's path frame: (s along it, e to its left), each (M,) [m]."""


def leg_points(hits: Hits, lp: LegPlan) -> LegPoints | None:
    """The hits in the path frame of leg `lp`; None when there are none."""
    return hits.in_frame(lp.start.x, lp.start.y, math.cos(lp.heading_rad), math.sin(lp.heading_rad))


def _nearest_in_corridor(
    along: FloatArray,
    across: FloatArray,
    front: float,
    along_max: float,
    half_across: float,
    nav: NavParams,
) -> float | None:
    """The least `along` [m] of the points in the corridor ahead of the robot's `front`:
    from just behind it up to `along_max`, within half its width plus the corridor margin."""
    sel = (
        (along > front - 0.05)
        & (along < along_max)
        & (np.abs(across) < half_across + nav.corridor_margin_m)
    )
    return float(along[sel].min()) if sel.any() else None


def obstacle_ahead(
    hits: Hits, lp: LegPlan, s_robot: float, half_along: float, half_across: float, nav: NavParams
) -> float | None:
    """Along-leg position [m] of the nearest unexpected hit in the robot's corridor ahead,
    up to the protection distance beyond the footprint on the waypoint."""
    pts = leg_points(hits, lp)
    if pts is None:
        return None
    front = s_robot + half_along
    along_max = min(front + nav.detect_m, lp.distance_m + half_along + nav.protection_m)
    return _nearest_in_corridor(*pts, front, along_max, half_across, nav)


ON_RECT_M = 0.05  # [m] a hit this close to an obstacle's rectangle is a hit on it


def obstacles_in_way(
    hits: Hits,
    lp: LegPlan,
    s_from: float,
    s_to: float,
    half_across: float,
    nav: NavParams,
    known: set[str] | frozenset[str] = frozenset(),
) -> set[str]:
    """The ids of the fab's obstacles (robots aside, and those in `known`) with a hit on
    leg `lp`'s corridor between `s_from` and `s_to` along it [m]: what the lasers saw in
    the way, obstacle by obstacle."""
    fab = [o for o in hits.sources if o.id not in known and robot_of(o.id) is None]
    if not fab:
        return set()  # only robots and obstacles already seen: no hit to place
    pts = leg_points(hits, lp)
    if pts is None:
        return set()
    along, across = pts
    way = (
        (along >= s_from) & (along <= s_to) & (np.abs(across) < half_across + nav.corridor_margin_m)
    )
    if not way.any():
        return set()
    xy = hits.points[way]
    out: set[str] = set()
    for o in fab:
        r = o.rect
        c, s = math.cos(r.yaw), math.sin(r.yaw)
        dx, dy = xy[:, 0] - r.cx, xy[:, 1] - r.cy
        u, w = c * dx + s * dy, -s * dx + c * dy
        on = (np.abs(u) <= r.length_m / 2 + ON_RECT_M) & (np.abs(w) <= r.width_m / 2 + ON_RECT_M)
        if on.any():
            out.add(o.id)
    return out


def line_ahead(
    hits: Hits, line: Line, s_robot: float, half_along: float, half_across: float, nav: NavParams
) -> float | None:
    """Position along `line` [m] of the nearest unexpected hit in the corridor the robot
    will still sweep on it."""
    pts = hits.in_frame(line.ox, line.oy, line.ux, line.uy)
    if pts is None:
        return None
    front = s_robot + half_along
    along_max = min(front + nav.detect_m, line.length + half_along)
    return _nearest_in_corridor(*pts, front, along_max, half_across, nav)


def body_extent(
    pts: LegPoints, gaps_m: FloatArray, s_near: float, side_reach: float
) -> tuple[float, float] | None:
    """(e_lo, e_hi) [m]: the lateral extent of the obstacle whose near face is at `s_near`,
    from its hits within `side_reach` of the path; None when none is seen."""
    s_hits, e_hits = pts
    body = (
        (s_hits >= s_near - 0.05)
        & (s_hits <= s_near + ASSUMED_DEPTH_M)
        & (np.abs(e_hits) <= side_reach)
    )
    if not body.any():
        return None
    # the edge lies at most one beam gap beyond the outermost hit on it
    gaps = gaps_m[body]
    e_body = e_hits[body]
    lo, hi = int(np.argmin(e_body)), int(np.argmax(e_body))
    return float(e_body[lo] - gaps[lo]), float(e_body[hi] + gaps[hi])


def choose_bypass(
    pts: LegPoints,
    fab_map: FabMap,
    lp: LegPlan,
    s_robot: float,
    s_near: float,
    e_lo: float,
    e_hi: float,
    half_along: float,
    half_across: float,
    nav: NavParams,
) -> tuple[Action, float]:
    """Left if the map and the lasers leave room beside the obstacle, else right, else
    wait (paper section 3.3); with the lateral offset [m] to pass at."""
    s_hits, e_hits = pts
    # Near the leg's end the bypass rejoins at the waypoint: the room it needs ends
    # there, however far the obstacle may reach beyond it.
    s_far = min(
        s_near + ASSUMED_DEPTH_M + nav.clearance_m + 2 * half_along,
        lp.distance_m + half_along,
    )
    if s_far <= s_robot:
        return "wait", 0.0
    for side, edge in ((1, e_hi), (-1, e_lo)):
        e_target = edge + side * (nav.clearance_m + half_across)
        if abs(e_target) > nav.max_bypass_offset_m:
            continue
        outer = abs(e_target) + half_across + nav.clearance_m
        room = lateral_clearance(
            fab_map,
            (lp.start.x, lp.start.y),
            lp.heading_rad,
            s_robot - half_along,
            s_far,
            0.0,
            side,
        )
        # lasers: anything else unexpected in the strip the robot would use
        strip = (
            (s_hits >= s_robot - half_along)
            & (s_hits <= s_far)
            & (side * e_hits > side * edge + 0.05)
            & (side * e_hits <= outer)
        )
        if room >= outer and not strip.any():
            return ("bypass_left" if side > 0 else "bypass_right"), e_target
    return "wait", 0.0


def far_side(hits: Hits, lp: LegPlan, s_near: float, e_lo: float, e_hi: float) -> float | None:
    """Along-leg position [m] of the far side of the obstacle being passed, as far as its
    side face is seen (one beam gap beyond the farthest hit at most); None if unseen."""
    pts = leg_points(hits, lp)
    if pts is None:
        return None
    s_hits, e_hits = pts
    side_face = (
        (s_hits >= s_near - 0.05)
        & (e_hits >= e_lo - 0.1)
        & (e_hits <= e_hi + 0.1)
        & (s_hits <= s_near + MAX_BYPASS_DEPTH_M)
    )
    if not side_face.any():
        return None
    s_side = s_hits[side_face]
    far = int(np.argmax(s_side))
    return float(s_side[far] + hits.gaps_m[side_face][far])


def waypoint_blocked(
    hits: Hits, lp: LegPlan, half_along: float, half_across: float, nav: NavParams
) -> bool:
    """Whether anything unexpected stands within the clearance of the robot's footprint on
    the waypoint at the end of `lp`, or within the protection distance ahead of it."""
    pts = leg_points(hits, lp)
    if pts is None:
        return False
    s_hits, e_hits = pts
    ds = s_hits - lp.distance_m
    behind_m = half_along + nav.clearance_m
    ahead_m = half_along + max(nav.clearance_m, nav.protection_m)
    reach_e = half_across + nav.clearance_m
    return bool(((ds >= -behind_m) & (ds <= ahead_m) & (np.abs(e_hits) <= reach_e)).any())
