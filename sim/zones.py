"""The fab floor cut into zones: the places the obstacle model learns about.

A zone is a square cell of a grid laid on the map's bounds from their lower-left corner
(`ZONE_M` on a side by default; the cells on the upper and right edges are cut by the
bounds). Cells are ids, not shapes drawn by hand: any map gets zones, the aisle between
two bays falls into the few cells it crosses, and a route's metres in each zone are exact
(a straight leg is clipped to each cell it crosses).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from sim.fabmap import FabMap

ZONE_M = 10.0
"""[m] side of a zone: long enough that a zone sees traffic, short enough to tell one
aisle from the open floor beside it."""


@dataclass(frozen=True, slots=True)
class Zone:
    id: str  # "z<col>-<row>", col from the left, row from the bottom, both from 0
    col: int
    row: int
    x0: float  # [m] world frame, lower-left corner
    y0: float
    x1: float  # [m] upper-right corner
    y1: float

    @property
    def centre(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2


@dataclass(frozen=True, slots=True)
class ZoneGrid:
    """Square zones over the bounds (xmin, ymin, xmax, ymax) of a map."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float
    size_m: float = ZONE_M

    @classmethod
    def of_map(cls, fab_map: FabMap, size_m: float = ZONE_M) -> ZoneGrid:
        if not (math.isfinite(size_m) and size_m > 0):
            raise ValueError(f"a zone's side must be a positive number of metres; got {size_m}")
        return cls(*fab_map.bounds, size_m=size_m)

    @property
    def cols(self) -> int:
        return max(1, math.ceil((self.xmax - self.xmin) / self.size_m - 1e-9))

    @property
    def rows(self) -> int:
        return max(1, math.ceil((self.ymax - self.ymin) / self.size_m - 1e-9))

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """(col, row) of the zone holding (x, y); points outside the bounds go to the edge."""
        col = math.floor((x - self.xmin) / self.size_m)
        row = math.floor((y - self.ymin) / self.size_m)
        return min(max(col, 0), self.cols - 1), min(max(row, 0), self.rows - 1)

    def zone_at(self, x: float, y: float) -> str:
        col, row = self.cell(x, y)
        return zone_id(col, row)

    def zone(self, zone: str) -> Zone:
        """The zone named `zone`; ValueError if the grid has none of that name."""
        col, row = parse_zone_id(zone)
        if not (0 <= col < self.cols and 0 <= row < self.rows):
            raise ValueError(
                f"zone {zone!r} is not on this map: columns 0 to {self.cols - 1}, "
                f"rows 0 to {self.rows - 1}"
            )
        x0 = self.xmin + col * self.size_m
        y0 = self.ymin + row * self.size_m
        return Zone(
            zone,
            col,
            row,
            x0,
            y0,
            min(x0 + self.size_m, self.xmax),
            min(y0 + self.size_m, self.ymax),
        )

    def zones(self) -> Iterator[Zone]:
        for row in range(self.rows):
            for col in range(self.cols):
                yield self.zone(zone_id(col, row))

    def lengths(self, points: Sequence[tuple[float, float]]) -> dict[str, float]:
        """Metres of the polyline through `points` in each zone it crosses."""
        out: dict[str, float] = {}
        for (ax, ay), (bx, by) in itertools.pairwise(points):
            for zone, metres in self.segment_lengths(ax, ay, bx, by):
                out[zone] = out.get(zone, 0.0) + metres
        return out

    def segment_lengths(
        self, ax: float, ay: float, bx: float, by: float
    ) -> list[tuple[str, float]]:
        """The straight segment a -> b cut at every zone edge: (zone, metres), in order."""
        length = math.hypot(bx - ax, by - ay)
        if length <= 0.0:
            return []
        cuts = {0.0, 1.0}
        for a, b, lo, n in ((ax, bx, self.xmin, self.cols), (ay, by, self.ymin, self.rows)):
            if b == a:
                continue
            for k in range(1, n):
                u = (lo + k * self.size_m - a) / (b - a)
                if 0.0 < u < 1.0:
                    cuts.add(u)
        us = sorted(cuts)
        out: list[tuple[str, float]] = []
        for u0, u1 in itertools.pairwise(us):
            um = (u0 + u1) / 2
            zone = self.zone_at(ax + (bx - ax) * um, ay + (by - ay) * um)
            metres = (u1 - u0) * length
            if out and out[-1][0] == zone:
                out[-1] = (zone, out[-1][1] + metres)
            else:
                out.append((zone, metres))
        return out


def zone_id(col: int, row: int) -> str:
    return f"z{col}-{row}"


def parse_zone_id(zone: str) -> tuple[int, int]:
    """(col, row) of a zone id "z<col>-<row>"; ValueError naming the expected form."""
    body = zone[1:] if zone.startswith("z") else ""
    col, sep, row = body.partition("-")
    if not (sep and col.isdigit() and row.isdigit()):
        raise ValueError(f"a zone id looks like 'z3-2' (column 3, row 2); got {zone!r}")
    return int(col), int(row)
