"""The cells of a route's samples, found once per leg and kept while the leg is on some
robot's route (`sim.traffic`): a route is sampled on a grid fixed to each leg, so that a
robot driving along it meets the same samples decision after decision."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim import cells

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Leg = tuple[float, float, float, float]  # [m] (x0, y0, x1, y1)


@dataclass(frozen=True, slots=True)
class LegGrid:
    """One leg's grid: its samples (from 0 every `step_m`, and its end) and the cells each
    sample's disc touches, sample by sample."""

    s_m: FloatArray  # (g,) [m] along the leg, increasing
    keys: IntArray  # (m,) the cells of every sample's disc, in the order of the samples
    start: IntArray  # (g + 1,) sample i's cells are keys[start[i]:start[i + 1]]


class RouteCells:
    """`cells.disc_cells` of a route's samples, from each leg's grid found once. A sample
    off its leg's grid (the robot's own place) is looked at on its own."""

    def __init__(self, radius_m: float, cell_m: float, step_m: float) -> None:
        self.radius_m = radius_m
        self.cell_m = cell_m
        self.step_m = step_m
        self._grids: dict[Leg, LegGrid] = {}
        self._used: dict[Leg, LegGrid] = {}  # since `forget_unused` was called last

    def forget_unused(self) -> None:
        """Drop the legs not asked for since the last call (routes no robot drives now)."""
        self._grids, self._used = self._used, {}

    def grid(self, leg: Leg) -> LegGrid:
        got = self._used.get(leg) or self._grids.get(leg)
        if got is None:
            got = self._make(leg)
        self._used[leg] = got
        return got

    def _make(self, leg: Leg) -> LegGrid:
        x0, y0, x1, y1 = leg
        length = math.hypot(x1 - x0, y1 - y0)
        ux, uy = (x1 - x0) / length, (y1 - y0) / length
        step = self.step_m
        # as a route samples a leg it enters at its start (`Traffic._sample`)
        first = math.ceil(1e-6 / step) * step
        s = np.concatenate(([0.0], np.arange(first, length, step), [length]))
        s = s[np.concatenate(([True], np.diff(s) > 1e-6))]
        keys, point = cells.disc_cells(
            np.column_stack((x0 + s * ux, y0 + s * uy)), self.radius_m, self.cell_m
        )
        start = np.searchsorted(point, np.arange(len(s) + 1))
        return LegGrid(s, keys, start)

    def disc_cells(
        self,
        xy: FloatArray,
        leg_of: list[tuple[Leg, int, int]],
        s_on_leg: FloatArray,
    ) -> tuple[IntArray, IntArray]:
        """`cells.disc_cells(xy, radius_m, cell_m)` for a route's samples `xy` (n, 2):
        `leg_of` gives each leg's samples (leg, first, end) and `s_on_leg` (n,) [m] where
        each lies along its leg. A sample whose place is exactly a grid sample's takes that
        sample's cells (the same point, so the same cells); the others are looked at."""
        parts_keys: list[IntArray] = []
        parts_point: list[IntArray] = []
        off_grid = np.zeros(len(xy), dtype=bool)
        for leg, j0, j1 in leg_of:
            g = self.grid(leg)
            sv = s_on_leg[j0:j1]
            idx = np.minimum(np.searchsorted(g.s_m, sv), len(g.s_m) - 1)
            on = g.s_m[idx] == sv
            off_grid[j0:j1] = ~on
            at = idx[on]
            lo, hi = g.start[at], g.start[at + 1]
            count = hi - lo
            total = int(count.sum())
            if total:
                first = np.repeat(lo - np.cumsum(count) + count, count)
                parts_keys.append(g.keys[first + np.arange(total)])
                parts_point.append(np.repeat(np.flatnonzero(on) + j0, count))
        rest = np.flatnonzero(off_grid)
        if len(rest):
            keys, point = cells.disc_cells(xy[rest], self.radius_m, self.cell_m)
            parts_keys.append(keys)
            parts_point.append(rest[point])
        if not parts_keys:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        keys = np.concatenate(parts_keys)
        point = np.concatenate(parts_point)
        order = np.argsort(point, kind="stable")  # each sample's cells keep their order
        out_keys: IntArray = keys[order]
        out_point: IntArray = point[order]
        return out_keys, out_point
