"""The lasers' scene: the map's rectangles within reach packed once per metre of travel,
the other robots' footprints added per scan from rows packed once per footprint."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from sim.geometry import RectSet, rect_row
from sim.types import Obstacle, Rect

REACH_SLACK_M = 1e-3  # [m] a footprint this much beyond the beams' reach is still cast

Packed = tuple[float, float, float, bytes]
"""A rectangle as the scene takes it: centre x, y [m], half diagonal [m], `rect_row`."""


def packed(rect: Rect) -> Packed:
    """`rect` as the scene takes it (`Packed`)."""
    hl, hw = rect.length_m / 2, rect.width_m / 2
    return rect.cx, rect.cy, math.sqrt(hl * hl + hw * hw), rect_row(rect)


@dataclass(frozen=True, slots=True, eq=False)
class Footprint(Obstacle):
    """A robot's chassis as the others' lasers see it (its rectangle of kind "robot"): an
    `Obstacle` packed for the scene once, by the first scan that needs it, however many
    robots see it. Equal to a footprint of the same fields, as an `Obstacle` is."""

    _packed: Packed | None = field(default=None, init=False, repr=False)

    def packed(self) -> Packed:
        """`packed(self.rect)`, computed on the first call."""
        out = self._packed
        if out is None:
            out = packed(self.rect)
            object.__setattr__(self, "_packed", out)
        return out


class LaserScene:
    """What one robot's sweeps are cast against, kept between its scans.

    The map's rectangles that may come within `reach_m` [m] (the lasers' range plus the
    chassis' half diagonal) and the obstacles that stand still (any kind but "robot")
    are culled and packed once per `slack_m` [m] of travel, or when those obstacles
    change (another object that is not equal). The robots' footprints move under the same
    id: those within reach are added at each scan from their packed rows (one array, no
    checks), and a scan with none within reach is cast against the static set alone.
    What is left out lies beyond every beam's range, so each range is that of the map and
    every obstacle together, to the bit. A footprint whose centre is not finite is left out.
    """

    def __init__(self, map_rects: RectSet, reach_m: float, slack_m: float) -> None:
        self.map_rects = map_rects
        self.reach_m = reach_m
        self.slack_m = slack_m
        self.near_map: RectSet = map_rects
        """The map's rectangles near the robot, as culled at the last cull."""
        self._cull_xy = (math.inf, math.inf)
        self._static: RectSet = map_rects  # the near map, then the standing obstacles
        self._standing: tuple[Obstacle, ...] | None = None
        self._rows: list[bytes] = []  # the static set's rows, then the footprints'
        self._scene: RectSet = map_rects

    @property
    def static(self) -> RectSet:
        """The near map and the standing obstacles near: the scene of a scan that has no
        footprint within reach."""
        return self._static

    def at(self, x_m: float, y_m: float, alive: Sequence[Obstacle]) -> RectSet:
        """The scene of a sweep from the chassis centre (`x_m`, `y_m`) [m] against the map
        and the obstacles `alive`; the same object again when nothing in it changed."""
        reach = self.reach_m + REACH_SLACK_M
        footprints: list[bytes] = []
        standing: list[Obstacle] = []
        for o in alive:
            if type(o) is Footprint:
                p = o._packed or o.packed()
            elif o.rect.kind == "robot":
                p = packed(o.rect)
            else:
                standing.append(o)
                continue
            dx, dy, r = p[0] - x_m, p[1] - y_m, reach + p[2]
            if dx * dx + dy * dy <= r * r:  # its far corner within a beam's reach
                footprints.append(p[3])
        still = tuple(standing)
        moved = math.hypot(x_m - self._cull_xy[0], y_m - self._cull_xy[1])
        if moved > self.slack_m:
            # Only what the lasers can reach matters: cull once per `slack_m` of travel.
            self.near_map = self.map_rects.near(x_m, y_m, self.reach_m + self.slack_m)
            self._cull_xy = (x_m, y_m)
            self._standing = None
        if still != self._standing:  # the same objects, or equal ones
            static = self.near_map
            if standing:
                cx, cy = self._cull_xy
                others = RectSet.from_rects([o.rect for o in standing])
                static = static.merged(others.near(cx, cy, self.reach_m + self.slack_m))
            self._static = static
            self._standing = still
            self._rows = [static.rows()]
            self._scene = static
        if footprints != self._rows[1:]:
            rows = [self._rows[0], *footprints]
            self._scene = RectSet.from_rows(b"".join(rows)) if footprints else self._static
            self._rows = rows
        return self._scene
