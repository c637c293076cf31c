"""Where a robot can go aside: a free spot beside it off the others' routes, reservations and
discs, reachable in a straight line, and the point where it can go back onto its route."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sim.fabmap import FabMap
from sim.traffic_index import FleetIndex
from sim.traffic_orders import ON_ITS_WAY_MPS
from sim.traffic_paths import (
    Decision,
    FloatArray,
    IntArray,
    RoutePath,
    Sizes,
    segment_distance,
    to_segments,
)
from sim.traffic_types import Agent

Held = Mapping[str, tuple[IntArray, FloatArray]]  # by robot: the cells it holds, directions
REJOIN_LOOK_M = 15.0  # [m] the robots this near one going back onto its route are kept clear of
# [m] a robot with a mission that has no refuge beside it (inside an aisle with no room to
# pass) looks for one behind it, on the way it came, this far at most (out of the aisle)
BACK_OUT_M = 80.0
BACK_OUT_STEP_M = 1.0  # [m] the spots behind it are tried this far apart
# [s] from a decision until a robot served acts on its order (the next decision's half
# second, the relay to its worker): a robot going back onto its route keeps clear of the
# routes of the moving robots near it as far as they come in this time more than its way
# back takes
REJOIN_LAG_S = 1.0


@dataclass(frozen=True, slots=True)
class RefugeArea:
    """What a refuge of one robot must keep clear of, round where it stands (one decision)."""

    robot: str
    apart_m: float  # [m] from another robot's disc, or a route, to a refuge's
    index: FleetIndex | None  # the decision's fleet index (`cull`), else None
    taken: IntArray  # cells the others hold (and, without the index, their routes and discs)
    under: IntArray  # cells others stand on, or hold where it does not stand already
    ends: FloatArray  # (k, 4) the others' route legs nearby: x0, y0, x1, y1 [m]
    near: FloatArray  # (n, 2) the other robots nearby [m]


@dataclass(frozen=True, slots=True)
class SpotFinder:
    """The refuges of one map, for robots of one size."""

    fab_map: FabMap
    sizes: Sizes

    def find(self, agent: Agent, d: Decision, held: Held) -> tuple[float, float] | None:
        """The nearest free spot beside `agent` that no other route, reservation or robot
        needs, reachable in a straight line that keeps its disc clear of every other
        robot's; None when there is none. One without a mission that has none within
        reach goes first to a point (`way_to`) from which one is: that point is its
        refuge for now, and the next decision finds it the rest of the way."""
        pa = d.paths.get(agent.id)
        heading = pa.heading if pa is not None else 0.0
        limit = self.sizes.params.refuge_m
        options = sorted(
            (math.hypot(ds, de), ds, de)
            for ds in (0.0, -1.0, 1.0, -2.0, 2.0, -3.0, 3.0)
            for de in (-3.0, -2.5, -2.0, -1.5, 1.5, 2.0, 2.5, 3.0)
            if math.hypot(ds, de) <= limit
        )
        if pa is None:
            # one without a mission has no route of its own to keep off: straight ahead or
            # back too, once nothing beside it will do (idle on another's goal against the
            # fixtures, with idle robots and routes on the open side, it found none)
            options += [(abs(ds), ds, 0.0) for ds in (-1.5, 1.5, -2.0, 2.0, -2.5, 2.5, -3.0, 3.0)]
        here = (agent.x, agent.y)
        # looked for round where it stands, and, without a mission, round the points on
        # its way (`limit` farther)
        reach = limit * (2 if pa is None else 1)
        area = self.area(agent, d, held, reach)
        spot = self.free_spot(here, heading, options, area)
        if spot is not None:
            return spot
        if pa is not None:
            return self.behind(agent, heading, d, held)
        return self.way_to(here, options, area)

    def behind(
        self, agent: Agent, heading: float, d: Decision, held: Held
    ) -> tuple[float, float] | None:
        """For one with a mission that has no refuge beside it (inside an aisle with no
        room to pass, face to face with another robot there): the nearest free spot behind
        it, on the line it came along and as far beside that line as a refuge beside it
        may be, up to `BACK_OUT_M` back while that line stays free of fixtures; it backs
        out of the aisle in a straight line (`free_spot`'s checks). None when there is
        none."""
        here = (agent.x, agent.y)
        c, s = math.cos(heading), math.sin(heading)
        radius = self.sizes.radius_m
        side = 2 * self.sizes.disc_m  # (only between fixtures on both sides: an aisle)
        if any(
            self.fab_map.is_free(here[0] - s * e, here[1] + c * e, radius) for e in (-side, side)
        ):
            return None
        far = BACK_OUT_STEP_M * 2
        while far < BACK_OUT_M:  # how far back the line it came along is free
            nxt = far + BACK_OUT_STEP_M
            if not self.fab_map.segment_is_free(
                here, (here[0] - c * nxt, here[1] - s * nxt), radius
            ):
                break
            far = nxt
        limit = self.sizes.params.refuge_m
        sides = (0.0, -1.5, 1.5, -2.0, 2.0, -2.5, 2.5, -3.0, 3.0)
        options = [
            (back, -back, de)
            for back in np.arange(2 * BACK_OUT_STEP_M, far + limit, BACK_OUT_STEP_M).tolist()
            for de in sides
        ]
        area = self.area(agent, d, held, far + limit)
        return self.free_spot(here, heading, options, area)

    def way_to(
        self,
        here: tuple[float, float],
        options: Sequence[tuple[float, float, float]],
        area: RefugeArea,
    ) -> tuple[float, float] | None:
        """For one without a mission with no refuge in a straight line (one robot in the
        refuge beside it, another behind it on the route it stands on): the nearest point
        within `refuge_m` it can drive to in a straight line from which one is, as
        `free_spot` judges both lines; on that point it may stand on others' routes for a
        moment, never under their discs, nor in their held cells unless it stands in them
        already (on the goal of the robot behind it, in what that one holds). None when
        there is none."""
        for _, ds, de in options:
            via = (here[0] + ds, here[1] + de)
            if not self.reachable(here, via, area) or self.on_others(via, area):
                continue
            if self.free_spot(via, 0.0, options, area) is not None:
                return via
        return None

    def area(self, agent: Agent, d: Decision, held: Held, reach_m: float) -> RefugeArea:
        """What a refuge of `agent` within `reach_m` [m] of it must keep clear of."""
        paths, occ, by_id = d.paths, d.occ, d.by_id
        apart = 2 * self.sizes.disc_m + self.sizes.params.cell_m
        index = d.index() if d.cull else None
        # what the others hold lies on their routes (`Grants.prune`, `Grants.grant`), but
        # it is asked for all the same: held cells are few
        theirs = [k for rid, (k, _) in held.items() if rid != agent.id and len(k)]
        discs = [k for rid, k in occ.items() if rid != agent.id]
        busy = list(theirs)
        if index is None:
            busy += [pb.uniq for rid, pb in paths.items() if rid != agent.id]
            busy += discs
        # and clear of the others' whole routes, not only of what the horizon shows of them
        if index is None:
            legs = [
                (leg.x0, leg.y0, leg.x1, leg.y1)
                for rid, pb in paths.items()
                if rid != agent.id
                for leg in pb.agent.route
            ]
            ends = np.array(legs, dtype=float).reshape(-1, 4)
            close = [
                b
                for b in by_id.values()
                if b.id != agent.id and math.hypot(b.x - agent.x, b.y - agent.y) < reach_m + apart
            ]
        else:  # the legs that may come within `apart` of a spot within `reach_m` of it
            ends = index.legs_near(agent.x, agent.y, reach_m + apart, agent.id)
            close = [
                by_id[r] for r in index.robots_near(agent.x, agent.y, reach_m + apart, agent.id)
            ]

        def cells_of(parts: list[IntArray]) -> IntArray:
            return np.concatenate(parts) if parts else np.zeros(0, np.int64)

        # on its way it may cross what others hold where it stands in their way already
        mine = occ.get(agent.id, self.sizes.disc(agent.x, agent.y))
        crossing = [k for k in theirs if not np.isin(mine, k).any()]
        return RefugeArea(
            agent.id,
            apart,
            index,
            cells_of(busy),
            cells_of(crossing + discs),
            ends,
            np.array([(b.x, b.y) for b in close], dtype=float).reshape(-1, 2),
        )

    def free_spot(
        self,
        here: tuple[float, float],
        heading: float,
        options: Sequence[tuple[float, float, float]],
        area: RefugeArea,
    ) -> tuple[float, float] | None:
        """The first of `options` ((distance, along, beside) [m] in the frame at `here`
        turned by `heading`) that is free of fixtures, of the others' routes, held cells
        and discs, and reachable from `here` (`reachable`)."""
        c, s = math.cos(heading), math.sin(heading)
        room = self.sizes.radius_m + self.sizes.nav.clearance_m
        for _, ds, de in options:
            x = here[0] + c * ds - s * de
            y = here[1] + s * ds + c * de
            if not self.fab_map.is_free(x, y, room):
                continue
            if len(area.ends) and to_segments(x, y, area.ends).min() < area.apart_m:
                continue
            disc = self.sizes.disc(x, y)
            if np.isin(disc, area.taken).any():
                continue
            if area.index is not None and area.index.taken_by_others(disc, area.robot):
                continue
            if not self.reachable(here, (x, y), area):
                continue
            return (x, y)
        return None

    def reachable(
        self, here: tuple[float, float], there: tuple[float, float], area: RefugeArea
    ) -> bool:
        """Whether a robot at `here` can drive straight to `there`: a free line on the map
        that comes no nearer another robot than `apart_m`, or than it is now."""
        radius = self.sizes.radius_m
        if not self.fab_map.is_free(there[0], there[1], radius + self.sizes.nav.clearance_m):
            return False
        if not self.fab_map.segment_is_free(here, there, radius):
            return False
        if not len(area.near):
            return True
        p = np.array(here)
        keep = np.minimum(area.apart_m, np.hypot(*(area.near - p).T) - 1e-6)
        return not bool((segment_distance(p, np.array(there), area.near) < keep).any())

    def on_others(self, xy: tuple[float, float], area: RefugeArea) -> bool:
        """Whether a disc at `xy` would stand where others stand, or in cells they hold
        where it does not stand already."""
        return bool(np.isin(self.sizes.disc(*xy), area.under).any())

    def way_back(
        self, pa: RoutePath, d: Decision, going: Mapping[str, FloatArray]
    ) -> tuple[float | None, str]:
        """(along [m] `pa`'s route, "") the first point it may go back to from where it
        stands aside, in a straight line that keeps its disc clear of every other robot's,
        of the ways back of those sent back before in this decision (`going`: by robot,
        points from where it stands to where it goes back) and of the routes of the moving
        robots as far as they come before it is back (`_coming`); (None, the nearest robot
        in the way) when there is none: it stays aside."""
        a = pa.agent
        by_id = d.by_id
        # (from a refuge behind it, out of an aisle, its way back is as long as the way out)
        look = REJOIN_LOOK_M
        if len(pa.s.xy):
            look += math.hypot(float(pa.s.xy[0, 0]) - a.x, float(pa.s.xy[0, 1]) - a.y)
        if d.cull:
            index = d.index()
            near = [by_id[r] for r in index.robots_near(a.x, a.y, look, a.id)]
        else:
            near = [
                b
                for b in by_id.values()
                if b.id != a.id and math.hypot(b.x - a.x, b.y - a.y) < look
            ]
        ways = [(rid, pts) for rid, pts in going.items() if rid != a.id]
        if not near and not ways:
            return 0.0, ""
        who = [b.id for b in near] + [rid for rid, pts in ways for _ in range(len(pts))]
        others = np.array([(b.x, b.y) for b in near] + [tuple(p) for _, pts in ways for p in pts])
        c_who, c_xy, c_ahead, c_v = self._coming(near, d)
        brake = self.sizes.nav.brake_mps2
        cruise = self.sizes.params.cruise_mps
        room = 2 * self.sizes.disc_m
        here = np.array([a.x, a.y])
        for j in range(len(pa.s.xy)):
            dist = segment_distance(here, pa.s.xy[j], others)
            if dist.min() < room:
                continue
            # (the moving robots' routes as far as they come while it goes back, twice
            # its way at cruise from a standstill, and then brake to a stop)
            t_back = REJOIN_LAG_S + 2 * float(np.hypot(*(pa.s.xy[j] - here))) / cruise
            k = c_ahead <= c_v * t_back + c_v * c_v / (2 * brake)
            if k.any() and segment_distance(here, pa.s.xy[j], c_xy[k]).min() < room:
                continue
            # (and a line the map leaves free: from a refuge behind it, out of an aisle,
            # only the points on the line it came along are)
            if self.fab_map.segment_is_free(here, pa.s.xy[j], self.sizes.radius_m):
                return float(pa.s.along_m[j]), ""
        if len(c_xy):
            others = np.vstack([others, c_xy])
            who += c_who
        dist = np.hypot(others[:, 0] - a.x, others[:, 1] - a.y)
        return None, who[int(np.argmin(dist))]

    def _coming(
        self, near: Sequence[Agent], d: Decision
    ) -> tuple[list[str], FloatArray, FloatArray, FloatArray]:
        """The route samples of the moving robots of `near`: whose each is, where, how far
        ahead of its robot [m], that robot's speed [m/s]. (A robot sent back onto its route
        clear of where one coming at 1.3 m/s stood, 2.4 m away, was passed 0.21 m apart:
        that one's order to follow it came when it was past where it had to stop.)"""
        who: list[str] = []
        xy, ahead, v = [], [], []
        for b in near:
            pb = d.paths.get(b.id)
            if pb is None or b.speed_mps <= ON_ITS_WAY_MPS or not len(pb.s.xy):
                continue
            n = len(pb.s.xy)
            who += [b.id] * n
            xy.append(pb.s.xy)
            ahead.append(pb.s.along_m - pb.s.along_m[0])
            v.append(np.full(n, b.speed_mps))
        if not who:
            return who, np.zeros((0, 2)), np.zeros(0), np.zeros(0)
        return who, np.vstack(xy), np.concatenate(ahead), np.concatenate(v)
