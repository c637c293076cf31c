"""The whole fleet's cells, route legs and positions at one traffic decision, indexed for
the questions the rules ask about one spot (is a refuge free, which robots stand near):
each answered from the few entries that can matter, not from every robot's."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# [m] what a prefilter keeps beyond the distance asked for: an entry it drops is this much
# farther away, so that rounding can never have let the exact test keep it
SLACK_M = 0.5


@dataclass(frozen=True, slots=True)
class FleetIndex:
    """One decision's fleet: the cells each robot's route and disc take, every leg of every
    route, every robot's position; robots are numbered in the order of `ids`."""

    ids: tuple[str, ...]
    number: Mapping[str, int]
    cells: IntArray  # (m,) sorted: every cell a robot's route or disc touches
    cell_owner: IntArray  # (m,) the robot of each
    ends: FloatArray  # (k, 4) [m] every route leg (x0, y0, x1, y1)
    leg_owner: IntArray  # (k,) the robot of each
    xy: FloatArray  # (n, 2) [m] every robot's position

    @classmethod
    def build(
        cls,
        ids: Iterable[str],
        xy: Iterable[tuple[float, float]],
        cells_of: Mapping[str, Iterable[IntArray]],
        legs_of: Mapping[str, Iterable[tuple[float, float, float, float]]],
    ) -> FleetIndex:
        """`ids` and `xy` in the same order; `cells_of` and `legs_of`: per robot (of `ids`),
        the cell sets and the legs it takes."""
        order = tuple(ids)
        number = {rid: i for i, rid in enumerate(order)}
        keys: list[IntArray] = []
        owners: list[IntArray] = []
        for rid, sets in cells_of.items():
            for k in sets:
                keys.append(k)
                owners.append(np.full(len(k), number[rid], np.int64))
        flat = np.concatenate(keys) if keys else np.zeros(0, np.int64)
        owner = np.concatenate(owners) if owners else np.zeros(0, np.int64)
        sort = np.argsort(flat, kind="stable")
        legs: list[tuple[float, float, float, float]] = []
        leg_owner: list[int] = []
        for rid, rows in legs_of.items():
            for row in rows:
                legs.append(row)
                leg_owner.append(number[rid])
        return cls(
            order,
            number,
            flat[sort],
            owner[sort],
            np.array(legs, dtype=float).reshape(-1, 4),
            np.array(leg_owner, dtype=np.int64),
            np.array(list(xy), dtype=float).reshape(-1, 2),
        )

    def taken_by_others(self, keys: IntArray, me: str) -> bool:
        """Whether a robot other than `me` has any of the cells `keys` on its route or
        under its disc."""
        if len(keys) == 0 or len(self.cells) == 0:
            return False
        lo = np.searchsorted(self.cells, keys, side="left")
        hi = np.searchsorted(self.cells, keys, side="right")
        mine = self.number.get(me, -1)
        for a, b in zip(lo.tolist(), hi.tolist(), strict=True):
            if b > a and bool((self.cell_owner[a:b] != mine).any()):
                return True
        return False

    def legs_near(self, x: float, y: float, reach_m: float, me: str) -> FloatArray:
        """(k', 4) the route legs of robots other than `me` that may come within `reach_m`
        [m] of (x, y): all that do, and a few that do not (a box test, `SLACK_M` wide)."""
        e = self.ends
        r = reach_m + SLACK_M
        keep = (
            (np.minimum(e[:, 0], e[:, 2]) <= x + r)
            & (np.maximum(e[:, 0], e[:, 2]) >= x - r)
            & (np.minimum(e[:, 1], e[:, 3]) <= y + r)
            & (np.maximum(e[:, 1], e[:, 3]) >= y - r)
            & (self.leg_owner != self.number.get(me, -1))
        )
        out: FloatArray = e[keep]
        return out

    def robots_near(self, x: float, y: float, within_m: float, me: str) -> list[str]:
        """The robots other than `me` closer than `within_m` [m] to (x, y), in the order of
        `ids`, by the same test as `math.hypot(bx - x, by - y) < within_m`."""
        xy = self.xy
        if len(xy) == 0:
            return []
        r = within_m + SLACK_M
        box = np.flatnonzero((np.abs(xy[:, 0] - x) <= r) & (np.abs(xy[:, 1] - y) <= r))
        out = []
        for i in box.tolist():
            rid = self.ids[i]
            bx, by = float(xy[i, 0]), float(xy[i, 1])
            if rid != me and math.hypot(bx - x, by - y) < within_m:
                out.append(rid)
        return out


def touching(routes: list[IntArray], marks: list[IntArray]) -> list[IntArray]:
    """For each robot i of a fleet (numbered as the lists), the robots j != i (sorted)
    whose `marks[j]` (cells, distinct per robot) share a cell with `routes[i]` (cells,
    distinct per robot); an empty route touches none."""
    n = len(routes)
    if n == 0:
        return []
    r_keys = np.concatenate(routes) if routes else np.zeros(0, np.int64)
    r_owner = np.repeat(np.arange(n, dtype=np.int64), [len(k) for k in routes])
    m_keys = np.concatenate(marks) if marks else np.zeros(0, np.int64)
    m_owner = np.repeat(np.arange(len(marks), dtype=np.int64), [len(k) for k in marks])
    sort = np.argsort(r_keys, kind="stable")
    r_keys, r_owner = r_keys[sort], r_owner[sort]
    lo = np.searchsorted(r_keys, m_keys, side="left")
    hi = np.searchsorted(r_keys, m_keys, side="right")
    count = hi - lo
    # every (route entry, mark entry) of one cell: the route entries lo..hi of each mark
    mark = np.repeat(np.arange(len(m_keys)), count)
    start = np.repeat(lo - np.cumsum(count) + count, count)
    entry = start + np.arange(len(mark))
    i, j = r_owner[entry], m_owner[mark]
    keep = i != j
    code = np.unique(i[keep] * len(marks) + j[keep])
    cut = np.searchsorted(code, np.arange(n + 1, dtype=np.int64) * len(marks))
    return [code[cut[k] : cut[k + 1]] - k * len(marks) for k in range(n)]
