"""Traffic between robots on one fab map: space reserved before it is entered.

The floor is cut into square cells (`sim.cells`). A cell a robot's route passes through is
*restricted* when the map leaves no room to bypass a robot standing there (a narrow aisle)
or when another robot's route passes through it in another direction (a crossing, or a
head-on meeting). A robot may enter restricted cells only when it holds them: before the
first restricted cell ahead it asks for the whole stretch up to the next place where it may
stand without blocking anyone (a cell no other route needs, or the end of its route), and
the stretch is granted at once or not at all, so that no robot ever holds cells while
waiting for others. Robots going the same way may hold the same cells (a platoon); others
may not. Requests are granted in order of urgency: a robot that can no longer stop short
of the stretch first, then the smaller margin, then the smaller id; a grant is kept until
the robot has driven past its cells.

Every robot's order is a *movement authority*: the point it must not pass (`Yield.hold`)
until told otherwise. A robot without its grant holds short of the stretch; a robot behind
another on its route holds the protection distance short of it (the hold moves as the
other moves: a follower keeps its gap without braking to a stop on its lasers). A robot
that stands where a robot with the right of way must pass and waits itself (two robots
swapping ends of an aisle) is sent to a refuge beside its route. A waiting robot's order
carries the predicted time of its release, from the reservations ahead of it, so that its
margin counts the wait the moment it is decided. docs/traffic.md gives the rules and why.

`Traffic` finds each decision's routes as cells and the broad phase, and hands them on:
`sim.traffic_turns` (the requests in turn) and `sim.traffic_grants` (the cells held),
`sim.traffic_orders` (following and the other orders), `sim.traffic_refuges` and
`sim.traffic_spots` (robots aside), `sim.traffic_rings` (rings of waits). The values they
share are in `sim.traffic_types` (re-exported here) and `sim.traffic_paths`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

from sim import cells
from sim.fabmap import FabMap
from sim.params import NavParams, RobotParams
from sim.traffic_grants import Grants
from sim.traffic_index import touching
from sim.traffic_narrow import Narrows
from sim.traffic_orders import SWEEP_M, follow, sweep
from sim.traffic_paths import (
    BoolArray,
    Decision,
    FloatArray,
    IntArray,
    RoutePath,
    Samples,
    Sizes,
    lookup,
    pair_gap,
)
from sim.traffic_refuges import Refuges
from sim.traffic_rings import Rings
from sim.traffic_routes import RouteCells
from sim.traffic_turns import Turns
from sim.traffic_types import (
    Agent,
    Deadlock,
    Hold,
    RouteLeg,
    TrafficParams,
    TrafficView,
    Yield,
    route_of,
)

__all__ = [
    "Agent",
    "Deadlock",
    "Hold",
    "RouteLeg",
    "Traffic",
    "TrafficParams",
    "TrafficView",
    "Yield",
    "route_of",
]

MAX_SEEN_M = 400.0  # [m] the farthest a route is looked at along a narrow stretch
EXIT_SEEN_M = 5.0  # [m] and a route through one is seen at least this far past its end


class Traffic:
    """Reservations for the robots of one map, decided every `params.period_s`: the cells
    held (`grants`), the robots aside (`aside`), the rings of waits found (`rings`)."""

    def __init__(
        self,
        fab_map: FabMap,
        robot: RobotParams | None = None,
        nav: NavParams | None = None,
        params: TrafficParams | None = None,
        cull: bool = True,
    ) -> None:
        """`cull`: the broad phase (`_neighbours`, `_touching`), the decision's fleet index
        (`Decision.index`) and what is kept across decisions (`_paths`, `_route_cells`, the
        fixtures culled for `narrow_of`); without it every pair is looked at and all is
        found anew, the reference these are tested against."""
        self.fab_map = fab_map
        self.cull = cull
        self.robot = robot or RobotParams()
        self.nav = nav or NavParams()
        self.params = params or TrafficParams()
        self.params.validate()
        r = self.robot
        p = self.params
        self.radius_m = math.hypot(r.length_m, r.width_m) / 2
        # a robot's disc: its footprint's circle and half the protective field; robots whose
        # discs touch no cell in common keep the field between their chassis
        self.disc_m = self.radius_m + p.field_m / 2
        # a robot without the grant holds its centre this far short of the first sample
        # it may not take: one sample and the protection distance (its lasers do not stop
        # it for the robots that pass)
        back_m = p.step_m + self.nav.protection_m
        # room a bypass of a robot standing on the route needs on one side of it
        bypass_room_m = r.width_m / 2 + 2 * self.nav.clearance_m + r.width_m
        gap_rad = math.radians(p.crossing_deg)
        self.sizes = Sizes(
            r, self.nav, p, self.radius_m, self.disc_m, back_m, bypass_room_m, gap_rad
        )
        self.narrows = Narrows(fab_map, self.sizes)
        self.grants = Grants(self.sizes, self.narrows)
        self.aside = Refuges(fab_map, self.sizes)
        self.rings = Rings()
        self.yields: dict[str, Yield] = {}
        self.deadlocks: list[Deadlock] = []
        self._last_paths: dict[str, RoutePath] = {}  # the last decision's (`_paths`)
        self._grids = RouteCells(self.disc_m, p.cell_m, p.step_m)  # (`_route_cells`)

    # ------------------------------------------------------------------ the decision

    def update(self, agents: Sequence[Agent], t_s: float) -> TrafficView:
        """Decide at world time `t_s`: drop what has been passed, grant what can be granted,
        give every robot its authority. The same view answers until the next call."""
        d = self._decision(agents, t_s)
        crossed = self._crossed(d.paths)
        restricted = {rid: self._restricted(pa, crossed[rid]) for rid, pa in d.paths.items()}
        turns = Turns(self.grants, d, restricted)
        turns.decide()
        out, at = turns.out, turns.at
        self._follow_all(d, out, at)
        held = self.grants.held
        self.aside.send_aside(out, turns.refused, d, held)
        making_room = self.aside.clear_the_way(out, at, d, held)
        found = self.rings.find(out, d, self.aside, held)
        final = self.aside.with_refuges(out, d, self.grants)
        self.yields = final
        self.deadlocks.extend(found)
        # a robot making room for another is not an obstacle to bypass for that one: it
        # waits for it to leave its route (bypassing, it would meet it on its way aside)
        standing = {
            a.id: frozenset(d.static - {a.id} - making_room.get(a.id, set())) for a in agents
        }
        counts = self.grants.counts()
        return TrafficView(dict(final), found, standing, counts, self.grants.reserved(d.paths))

    def _decision(self, agents: Sequence[Agent], t_s: float) -> Decision:
        """What the decision at `t_s` knows of the fleet, and the cells held pruned to what
        is still ahead."""
        by_id = {a.id: a for a in agents}
        paths = self._paths(agents)
        occ = self._discs(agents)
        # a robot without a mission is an obstacle to bypass once it has stood still for
        # `static_after_s` (till then it may yet make room, or be on its way aside)
        static = self._static(agents, by_id, paths, t_s)
        near = self._neighbours(agents, paths, occ)
        touch = self._touching(agents, paths, occ, near)
        self.grants.prune(paths)
        return Decision(t_s, by_id, paths, occ, static, near, touch, self.yields, self.cull)

    def _follow_all(self, d: Decision, out: dict[str, Yield], at: dict[str, float]) -> None:
        """Each robot's hold behind the robot ahead on its route, where that comes before
        the hold it has (`out`, at `at` [m] along its route)."""
        sweeps = {rid: sweep(pa, d.occ[rid], at.get(rid, math.inf)) for rid, pa in d.paths.items()}
        for pa in d.paths.values():
            rid = pa.agent.id
            fol = follow(pa, d, sweeps, self.aside.refuges, self.sizes)
            if fol is not None and (rid not in out or fol.hold_along < at[rid]):
                out[rid] = fol.order
                at[rid] = fol.hold_along

    def _neighbours(
        self, agents: Sequence[Agent], paths: Mapping[str, RoutePath], occ: Mapping[str, IntArray]
    ) -> dict[str, dict[str, None]]:
        """The broad phase: per robot, the others that share a cell with it, of their discs
        or of their routes' discs. Exact for every rule that compares two robots: each asks
        whether a disc, a route or a reservation of one (reservations lie on the route)
        touches a cell of the other's. All robots at once: every robot's cells sorted
        together, and the robots of each cell paired."""
        ids = [a.id for a in agents]
        if not self.cull:
            return {i: dict.fromkeys(j for j in ids if j != i) for i in ids}
        mine = [
            np.union1d(paths[a.id].uniq, occ[a.id]) if a.id in paths else occ[a.id] for a in agents
        ]
        keys = np.concatenate(mine) if mine else np.zeros(0, np.int64)
        owner = np.repeat(np.arange(len(agents)), [len(k) for k in mine])
        order, groups = cells.shared(keys)  # each robot's cells are distinct
        owner = owner[order]
        n = len(agents)
        codes = [np.unique(owner[at][:, :, None] * n + owner[at][:, None, :]) for at in groups]
        near: dict[str, dict[str, None]] = {i: {} for i in ids}
        if codes:
            code = np.unique(np.concatenate(codes))
            i, j = code // n, code % n
            keep = i != j
            i, j = i[keep], j[keep]
            # `code` is sorted by (i, j): each robot's neighbours come in the agents' order
            for a, b in zip(i.tolist(), j.tolist(), strict=True):
                near[ids[a]][ids[b]] = None
        return near

    def _touching(
        self,
        agents: Sequence[Agent],
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        near: Mapping[str, dict[str, None]],
    ) -> dict[str, list[str]]:
        """Per robot, the others whose disc, or route `SWEEP_M` on, touches a cell of its
        route, in the order of the agents (every other robot of `near`, its neighbours,
        without `cull`). A robot's sweep (`sweep`) lies within these cells, and so do the
        cells it stands on: a robot not among them is neither on the route
        (`Grants.request`, `Grants.blockers`) nor followed (`follow`)."""
        ids = [a.id for a in agents]
        if not self.cull:
            return {i: list(near[i]) for i in ids}
        empty = np.zeros(0, np.int64)
        routes = [paths[i].uniq if i in paths else empty for i in ids]
        marks = []
        for i in ids:
            pa = paths.get(i)
            if pa is None:
                marks.append(occ[i])
            else:
                marks.append(np.union1d(occ[i], pa.keys[pa.s.along_m[pa.point] <= SWEEP_M]))
        return {
            ids[k]: [ids[j] for j in near.tolist()]
            for k, near in enumerate(touching(routes, marks))
        }

    def _static(
        self,
        agents: Sequence[Agent],
        by_id: Mapping[str, Agent],
        paths: Mapping[str, RoutePath],
        t_s: float,
    ) -> set[str]:
        """The robots to bypass: those standing still for a reason of their own long enough
        to be an obstacle (`_is_static`), those without a mission that have stood as long,
        and those its lasers stopped for one of these. One its lasers stopped for a robot
        that stands for no reason of its own is not one: it goes on once that one has gone
        (bypassed, it is in the way of the one that bypasses it when both go on)."""
        out = {
            a.id
            for a in agents
            if (self._is_static(a, t_s) and a.waiting_for not in by_id)
            or (a.id not in paths and self._stood(a, t_s))
        }
        grew = True
        while grew:
            more = {
                a.id
                for a in agents
                if a.id not in out and a.waiting_for in out and self._is_static(a, t_s)
            }
            out |= more
            grew = bool(more)
        return out

    def _is_static(self, a: Agent, t_s: float) -> bool:
        """Standing still for a reason of its own long enough to be an obstacle."""
        return not a.yielding and self._stood(a, t_s)

    def _stood(self, a: Agent, t_s: float) -> bool:
        """Standing still for `static_after_s` at least."""
        return a.still_since_s is not None and t_s - a.still_since_s >= self.params.static_after_s

    # ------------------------------------------------------------------ cells

    def _paths(self, agents: Sequence[Agent]) -> dict[str, RoutePath]:
        """Every robot's route ahead as cells (`_path`). A robot whose route and place on it
        are those of the last decision (it stands, waiting) keeps the cells found then:
        they depend on nothing else."""
        paths: dict[str, RoutePath] = {}
        last = self._last_paths
        self._grids.forget_unused()
        for a in agents:
            if not a.route:
                continue
            before = last.get(a.id)
            if before is not None and before.agent.s_m == a.s_m and before.agent.route == a.route:
                paths[a.id] = dataclasses.replace(before, agent=a)
                continue
            path = self._path(a)
            if path is not None:
                paths[a.id] = path
        if self.cull:
            self._last_paths = paths
        return paths

    def _discs(self, agents: Sequence[Agent]) -> dict[str, IntArray]:
        """Every robot's disc (`_disc`), all in one look at the cells."""
        if not self.cull or not agents:
            return {a.id: self.sizes.disc(a.x, a.y) for a in agents}
        xy = np.array([(a.x, a.y) for a in agents], dtype=float)
        keys, point = cells.disc_cells(xy, self.disc_m, self.params.cell_m)
        order = np.lexsort((keys, point))  # by robot, then by cell: each robot's distinct
        keys, point = keys[order], point[order]
        cut = np.searchsorted(point, np.arange(len(agents) + 1))
        return {a.id: keys[cut[i] : cut[i + 1]] for i, a in enumerate(agents)}

    def _path(self, a: Agent) -> RoutePath | None:
        s = self._sample(a)
        if len(s.xy) == 0:
            return None
        # a route seen to end inside a narrow stretch is seen on to its end and a little
        # beyond: a robot must be able to ask for the whole aisle, and the others see
        # where it comes out
        reach = float(s.along_m[-1])
        while (
            self.narrow_of(s)[s.along_m >= s.along_m[-1] - EXIT_SEEN_M].any()
            and reach < MAX_SEEN_M
            and s.along_m[-1] >= reach - 1e-6
        ):
            reach += 20.0
            s = self._sample(a, reach)
        keys, point = self._route_cells(s)
        uniq, first = cells.first_touch(keys, point)
        theta = np.arctan2(s.tangent[:, 1], s.tangent[:, 0])
        inv = np.searchsorted(uniq, keys)
        last = np.zeros(len(uniq), dtype=np.int64)
        np.maximum.at(last, inv, point)
        return RoutePath(
            a, s, keys, point, uniq, first, theta[first], float(theta[0]), inv, theta[last], last
        )

    def _route_cells(self, s: Samples) -> tuple[IntArray, IntArray]:
        """`cells.disc_cells` of the samples `s`, from each leg's grid kept across
        decisions (`sim.traffic_routes`; not without `cull`)."""
        runs = np.flatnonzero(np.diff(s.leg) != 0) + 1
        if not self.cull or len(runs) + 1 != len(s.legs_sampled):
            return cells.disc_cells(s.xy, self.disc_m, self.params.cell_m)
        ends = [0, *runs.tolist(), len(s.leg)]
        leg_of = [
            ((leg.x0, leg.y0, leg.x1, leg.y1), ends[k], ends[k + 1])
            for k, leg in enumerate(s.legs_sampled)
        ]
        return self._grids.disc_cells(s.xy, leg_of, s.s_on_leg)

    def _restricted(self, pa: RoutePath, crossed: IntArray) -> BoolArray:
        """(n,) the samples of `pa` whose disc needs a reservation: in a narrow stretch,
        or touching one of `crossed`, the cells another route passes in another direction
        (`_crossed`)."""
        out = self.narrow_of(pa.s).copy()
        if len(crossed):
            out[pa.samples_touching(crossed)] = True
        return out

    def _crossed(self, paths: Mapping[str, RoutePath]) -> dict[str, IntArray]:
        """Per robot, the cells of its route that another robot's route passes in another
        direction (`crossing_deg` apart or more). All routes at once: every route's cells
        sorted together, each compared with the others of its cell."""
        ids = list(paths)
        if not self.cull:
            return {rid: self._crossed_pairwise(pa, paths) for rid, pa in paths.items()}
        out = {rid: np.zeros(0, np.int64) for rid in ids}
        if not ids:
            return out
        keys = np.concatenate([paths[r].uniq for r in ids])
        ang = np.concatenate([paths[r].ang for r in ids])
        ang_out = np.concatenate([paths[r].ang_out for r in ids])
        owner = np.repeat(np.arange(len(ids)), [len(paths[r].uniq) for r in ids])
        order, groups = cells.shared(keys)
        keys, ang, ang_out, owner = keys[order], ang[order], ang_out[order], owner[order]
        hit = np.zeros(len(keys), dtype=bool)
        for at in groups:  # (g, c): one cell's entries
            a, o = ang[at], ang_out[at]
            # each route's cells are distinct: the others of a cell are other robots
            apart = pair_gap(a[:, :, None], o[:, :, None], a[:, None, :], o[:, None, :]) >= (
                self.sizes.gap_rad
            )
            hit[at] = apart.any(axis=2)
        for i in np.unique(owner[hit]).tolist():
            out[ids[i]] = np.sort(keys[hit & (owner == i)])
        return out

    def _crossed_pairwise(self, pa: RoutePath, paths: Mapping[str, RoutePath]) -> IntArray:
        """`_crossed` of one robot, pair by pair (the reference of the broad phase)."""
        conflict: list[IntArray] = []
        for rid, pb in paths.items():
            if rid == pa.agent.id:
                continue
            idx, hit = lookup(pb.uniq, pa.uniq)
            if not hit.any():
                continue
            j = idx[hit]
            gap = pair_gap(pa.ang[hit], pa.ang_out[hit], pb.ang[j], pb.ang_out[j])
            conflict.append(pa.uniq[hit][gap >= self.sizes.gap_rad])
        return np.concatenate(conflict) if conflict else np.zeros(0, np.int64)

    def _sample(self, agent: Agent, reach: float | None = None) -> Samples:
        """The agent's remaining route from where it is, every `step_m`, as far as it
        goes within the horizon (at `cruise_mps`) or `reach` [m]."""
        p = self.params
        if reach is None:
            reach = p.horizon_s * p.cruise_mps + 2 * self.radius_m
        pts: list[FloatArray] = []
        along: list[FloatArray] = []
        legs: list[IntArray] = []
        s_on: list[FloatArray] = []
        tan: list[FloatArray] = []
        sampled: list[RouteLeg] = []
        done = 0.0
        for k, leg in enumerate(agent.route):
            length = leg.length_m
            s0 = 0.0
            if k == 0:  # (behind its leg's start, backed out: from where it stands)
                backed = agent.id in self.aside.backed
                s0 = min(agent.s_m if backed else max(agent.s_m, 0.0), length)
            if length <= 1e-9:
                continue
            ux, uy = (leg.x1 - leg.x0) / length, (leg.y1 - leg.y0) / length
            # on a grid fixed to the leg (not to the robot), so that what a robot asks
            # for and where it holds do not shift as it moves: only its own place is added
            first = math.ceil((s0 + 1e-6) / p.step_m) * p.step_m
            s = np.concatenate(([s0], np.arange(first, length, p.step_m), [length]))
            s = s[np.concatenate(([True], np.diff(s) > 1e-6))]
            pts.append(np.column_stack((leg.x0 + s * ux, leg.y0 + s * uy)))
            along.append(done + (s - s0))
            legs.append(np.full(len(s), leg.index, dtype=np.int64))
            s_on.append(s)
            tan.append(np.tile((ux, uy), (len(s), 1)))
            sampled.append(leg)
            done += length - s0
            if done > reach:
                break
        if not pts:
            empty = np.zeros((0, 2))
            return Samples(empty, np.zeros(0), np.zeros(0, np.int64), np.zeros(0), empty, ())
        return Samples(
            np.concatenate(pts),
            np.concatenate(along),
            np.concatenate(legs),
            np.concatenate(s_on),
            np.concatenate(tan),
            tuple(sampled),
        )

    def narrow_of(self, samples: Samples) -> BoolArray:
        """(n,) whether each sample is in a narrow stretch (`Narrows.of`)."""
        return self.narrows.of(samples, self.cull)
