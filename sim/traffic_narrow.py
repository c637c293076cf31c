"""The narrow stretches of routes: where neither side of a leg leaves room to bypass a robot
standing on it, looked up on the map once per leg."""

from __future__ import annotations

import math

import numpy as np

from sim.fabmap import FabMap
from sim.lasers import lateral_clearances
from sim.traffic_paths import BoolArray, FloatArray, Samples, Sizes
from sim.traffic_types import RouteLeg

NARROW_CHUNK = 256  # windows of the map looked at in one array (bounded memory)


class Narrows:
    """Each leg's narrow stretches, kept from the first look at the map on (by its ends)."""

    def __init__(self, fab_map: FabMap, sizes: Sizes) -> None:
        self.fab_map = fab_map
        self.sizes = sizes
        # per leg (x0, y0, x1, y1): the room beside it every `step_m` from its start [m]
        self.tables: dict[tuple[float, float, float, float], FloatArray] = {}

    def of(self, samples: Samples, cull: bool) -> BoolArray:
        """(n,) whether each sample is in a narrow stretch (looked up once per sampling: it
        costs a look at the map per leg the first time, so only head-on meetings ask).
        `cull`: only the fixtures near each window are looked at (`Traffic`)."""
        if samples.narrow is None:
            out = np.zeros(len(samples.xy), dtype=bool)
            for leg in samples.legs_sampled:
                mask = samples.leg == leg.index
                out[mask] = self.at(leg, samples.s_on_leg[mask], cull)
            samples.narrow = out
        return samples.narrow

    def at(self, leg: RouteLeg, s: FloatArray, cull: bool) -> BoolArray:
        """Whether, at each `s` along `leg`, neither side leaves room to bypass a robot
        standing on the route (computed once per leg, from the map)."""
        key = (leg.x0, leg.y0, leg.x1, leg.y1)
        table = self.tables.get(key)
        step = self.sizes.params.step_m
        room = self.sizes.bypass_room_m
        if table is None:
            length = leg.length_m
            heading = math.atan2(leg.y1 - leg.y0, leg.x1 - leg.x0)
            half = self.sizes.robot.length_m / 2
            grid = np.arange(0.0, length + step, step)
            table = np.zeros(len(grid))
            ch, sh = math.cos(heading), math.sin(heading)
            for k in range(0, len(grid), NARROW_CHUNK):
                g = grid[k : k + NARROW_CHUNK]
                rects = None
                if cull:
                    # only the fixtures that may come within the room a bypass needs of
                    # these windows: a side clearer than that is clear whatever lies beyond
                    mid = (float(g[0]) + float(g[-1])) / 2
                    reach = (float(g[-1]) - float(g[0])) / 2 + half + room + 1.0
                    rects = self.fab_map.rects.near(leg.x0 + ch * mid, leg.y0 + sh * mid, reach)
                table[k : k + len(g)] = np.maximum(
                    *(
                        lateral_clearances(
                            self.fab_map,
                            (leg.x0, leg.y0),
                            heading,
                            g - half,
                            g + half,
                            0.0,
                            side,
                            rects,
                        )
                        for side in (1, -1)
                    )
                )
            self.tables[key] = table
        i = np.clip(np.rint(s / step).astype(int), 0, len(table) - 1)
        out: BoolArray = table[i] < room
        return out
