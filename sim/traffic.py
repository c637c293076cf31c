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
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sim import cells
from sim.fabmap import FabMap
from sim.lasers import lateral_clearances
from sim.params import NavParams, RobotParams
from sim.traffic_index import FleetIndex, touching
from sim.traffic_paths import (
    BoolArray,
    FloatArray,
    IntArray,
    RoutePath,
    Samples,
    least_gap,
    lookup,
    off_route,
    pair_gap,
    segment_distance,
    to_segments,
)
from sim.traffic_routes import RouteCells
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
NARROW_CHUNK = 256  # windows of the map looked at in one array (bounded memory)
EXIT_SEEN_M = 5.0  # [m] and a route through one is seen at least this far past its end
# [m] a robot ahead is one whose disc, or its route this far on, touches the follower's
# route: two routes that merge are seen to before the discs meet
SWEEP_M = 2.0
RING_RETRY_S = 5.0  # [s] a ring not broken yet is looked at again this often
OFF_ROUTE_M = 0.15  # [m] farther than this from its leg's line, a robot is off its route
ON_ITS_WAY_MPS = 0.05  # [m/s] faster than this, a robot is on its way (the traffic rules)
STOP_SPARE_M = 0.05  # [m] a robot this close to its hold point and creeping onto it can stop there
# [m] two discs farther apart than this on the samples of a request do not conflict, cells
# shared or not: half a sample's step for the distance the samples miss between them
CLOSE_SPARE_M = 0.125


@dataclass(slots=True)
class _Request:
    rid: str
    j0: int  # the first restricted sample it does not hold
    j1: int  # the place it may stand at, beyond them
    hold_m: float  # [m] along its route: where it waits without the grant
    urgent: bool  # it can no longer stop short of them
    cells: IntArray  # the cells it asks for (those it does not hold yet)
    ang: FloatArray  # their directions of travel (where its route enters each)
    ang_out: FloatArray  # and where it last touches each (`RoutePath.ang_out`)


@dataclass(frozen=True, slots=True)
class _RefugeArea:
    """What a refuge of one robot must keep clear of, round where it stands (one decision)."""

    robot: str
    apart_m: float  # [m] from another robot's disc, or a route, to a refuge's
    index: FleetIndex | None  # the decision's fleet index (`cull`), else None
    taken: IntArray  # cells the others hold (and, without the index, their routes and discs)
    under: IntArray  # cells others stand on, or hold where it does not stand already
    ends: FloatArray  # (k, 4) the others' route legs nearby: x0, y0, x1, y1 [m]
    near: FloatArray  # (n, 2) the other robots nearby [m]


class Traffic:
    """Reservations for the robots of one map, decided every `params.period_s`."""

    def __init__(
        self,
        fab_map: FabMap,
        robot: RobotParams | None = None,
        nav: NavParams | None = None,
        params: TrafficParams | None = None,
        cull: bool = True,
    ) -> None:
        """`cull`: the broad phase (`_neighbours`, `_touching`), the decision's fleet index
        (`_fleet_index`) and what is kept across decisions (`_paths`, `_route_cells`, the
        fixtures culled for `_narrow_at`); without it every pair is looked at and all is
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
        self.back_m = p.step_m + self.nav.protection_m
        # room a bypass of a robot standing on the route needs on one side of it
        self.bypass_room_m = r.width_m / 2 + 2 * self.nav.clearance_m + r.width_m
        self._gap_rad = math.radians(p.crossing_deg)
        self._narrow: dict[tuple[float, float, float, float], FloatArray] = {}
        self.held: dict[str, tuple[IntArray, FloatArray]] = {}  # sorted cells, directions
        self.refuges: dict[str, tuple[float, float]] = {}  # robots sent aside, and where
        self.rejoining: set[str] = set()  # robots on their way back from a refuge
        # robots without a mission on their way to a refuge: for whom, and where to
        self.clearing: dict[str, tuple[str, tuple[float, float]]] = {}
        self.yields: dict[str, Yield] = {}
        self.deadlocks: list[Deadlock] = []
        self._rings: dict[tuple[str, ...], float] = {}  # rings found, and when last
        self._took: dict[str, IntArray] = {}  # cells granted by taking a grant back: kept
        # the decision in progress: per robot, the robots that may share a cell with it
        # (`_neighbours`), in the order of the agents
        self._near: dict[str, dict[str, None]] = {}
        # and per robot, those of its neighbours whose disc or route `SWEEP_M` on touch its
        # route (`_touching`): the only ones that can stand or come in its way
        self._touch: dict[str, list[str]] = {}
        self._last_paths: dict[str, RoutePath] = {}  # the last decision's (`_paths`)
        self._grids = RouteCells(self.disc_m, p.cell_m, p.step_m)  # (`_route_cells`)
        self._index: FleetIndex | None = None  # and its fleet, indexed once asked for
        # the refuges looked for since the cells held last changed (`_refuge`)
        self._spots: dict[str, tuple[float, float] | None] = {}

    # ------------------------------------------------------------------ the decision

    def update(self, agents: Sequence[Agent], t_s: float) -> TrafficView:
        """Decide at world time `t_s`: drop what has been passed, grant what can be granted,
        give every robot its authority. The same view answers until the next call."""
        by_id = {a.id: a for a in agents}
        paths = self._paths(agents)
        occ = self._discs(agents)
        # a robot without a mission is an obstacle to bypass once it has stood still for
        # `static_after_s` (till then it may yet make room, or be on its way aside)
        static = self._static(agents, by_id, paths, t_s)
        self._near = self._neighbours(agents, paths, occ)
        self._touch = self._touching(agents, paths, occ)
        self._index = None
        self._prune(paths)
        crossed = self._crossed(paths)
        restricted = {rid: self._restricted(pa, crossed[rid]) for rid, pa in paths.items()}
        requests: list[_Request] = []
        mouths: dict[str, _Request] = {}
        for rid, pa in paths.items():
            req = self._request(pa, restricted[rid], occ, t_s)
            if req is None:
                continue
            mouths[rid] = req
            if self._due(pa, req):
                requests.append(req)
        # who asks first: those that can no longer stop, those inside, those that have
        # waited `starve_s` already (no robot waits for ever behind a stream of robots
        # with smaller margins), then by margin
        starve = self.params.starve_s

        def starving(rid: str) -> bool:
            a = by_id[rid]
            return bool(
                a.yielding and a.still_since_s is not None and t_s - a.still_since_s >= starve
            )

        def turn(rid: str) -> tuple[bool, float, float, str]:
            # among those that starve, the one that has waited longest
            a = by_id[rid]
            since = a.still_since_s if starving(rid) and a.still_since_s is not None else 0.0
            return (not starving(rid), since, *_priority(a))

        requests.sort(key=lambda q: (not q.urgent, q.j0 > 0, *turn(q.rid)))
        prev = self.yields

        def waits_on(rid: str, other: str) -> bool:
            """Whether `rid` waits for `other`, through others: refused for them in this
            decision, or ordered to wait for them in the last one."""
            seen: set[str] = set()
            todo = [rid]
            while todo:
                x = todo.pop()
                if x == other:
                    return True
                if x in seen:
                    continue
                seen.add(x)
                todo.extend(refused.get(x, ()))
                y = prev.get(x)
                if y is not None and y.waits and y.for_robot:
                    todo.append(y.for_robot)
            return False

        out: dict[str, Yield] = {}
        at: dict[str, float] = {}  # [m] along its route: where each order holds the robot
        refused: dict[str, list[str]] = {}
        revoked: dict[str, str] = {}  # holders whose grant was taken back, and for whom
        queued: list[_Request] = []  # the requests refused so far, in order

        def queued_before(req: _Request) -> list[str]:
            """No overtaking: a robot refused earlier in this order (the smaller margin)
            keeps its turn over the stretch it waits for, against robots that hold nothing
            yet, and a robot that has waited `starve_s` against those that hold too: a
            stream going one way through an aisle (each robot holding the stretch behind
            it) does not keep the other way waiting for ever. Never against a robot it
            waits for, directly or through others (for the holder behind it on its way,
            say: refused for the queue, the robot in front of the holder kept the holder,
            and so the queue, waiting for good)."""
            if req.urgent:
                return []
            holds = len(self.held.get(req.rid, ((),))[0]) > 0
            return [
                q.rid
                for q in queued
                if not waits_on(q.rid, req.rid)
                and turn(q.rid) < turn(req.rid)
                and (not holds or starving(q.rid))
                and self._conflict(req, q.cells, q.ang, paths, q.rid)
            ]

        for req in requests:
            blockers = self._blockers(req, paths, occ, static)
            if blockers:
                kept = {b: self.held[b] for b in blockers if b in self.held}
                took = self._took.get(req.rid)
                if self._take_back(req, blockers, paths, occ, static, by_id, t_s):
                    if queued_before(req):
                        # it would wait all the same, for robots queued before it: nothing
                        # is taken back (taken back for a robot the queue then refused,
                        # a grant went back and forth between two decisions, and the
                        # holder between its refuge and its route, for good)
                        self.held.update(kept)
                        if took is None:
                            self._took.pop(req.rid, None)
                        else:
                            self._took[req.rid] = took
                    else:
                        revoked.update((b, req.rid) for b in blockers)
                        blockers = self._blockers(req, paths, occ, static)
            if not blockers:
                blockers = queued_before(req)
            if blockers:
                queued.append(req)
            if not blockers:
                self._grant(req)
                # its authority ends short of the next stretch it does not hold: if the
                # decisions stop coming, it stops there
                nxt = self._request(paths[req.rid], restricted[req.rid], occ, t_s)
                if nxt is None:
                    del mouths[req.rid]
                else:
                    mouths[req.rid] = nxt
                continue
            refused[req.rid] = blockers
            out[req.rid] = self._refused(req, blockers, paths, prev, t_s)
            at[req.rid] = req.hold_m
        for rid in revoked:
            again = self._request(paths[rid], restricted[rid], occ, t_s)
            if again is not None and rid not in out:
                blockers = self._blockers(again, paths, occ, static) or [revoked[rid]]
                refused[rid] = blockers
                out[rid] = self._refused(again, blockers, paths, prev, t_s)
                at[rid] = again.hold_m
                mouths.pop(rid, None)
        for rid, req in mouths.items():
            # not asked for yet: the authority ends short of it (a robot alone on the map
            # needs none: nobody can take the stretch before it asks)
            if rid not in out and len(by_id) > 1:
                out[rid] = self._mouth(paths[rid], req, t_s)
                at[rid] = req.hold_m
        sweep = {rid: self._sweep(pa, occ[rid], at.get(rid, math.inf)) for rid, pa in paths.items()}
        for rid, pa in paths.items():
            fol = self._follow(pa, paths, occ, sweep, static, prev, t_s, by_id)
            if fol is not None and (rid not in out or fol.hold_along < at[rid]):
                out[rid] = fol.order
                at[rid] = fol.hold_along
        self._spots = {}
        self._send_aside(out, refused, paths, occ, by_id, t_s)
        making_room = self._clear_the_way(out, at, paths, occ, by_id, t_s)
        found = self._cycles(out, paths, occ, by_id, t_s)
        final = self._with_refuges(out, paths, occ, by_id, t_s)
        self.yields = final
        self.deadlocks.extend(found)
        # a robot making room for another is not an obstacle to bypass for that one: it
        # waits for it to leave its route (bypassing, it would meet it on its way aside)
        standing = {a.id: frozenset(static - {a.id} - making_room.get(a.id, set())) for a in agents}
        held = {rid: len(k) for rid, (k, _) in self.held.items() if len(k)}
        return TrafficView(dict(final), found, standing, held, self._reserved(paths))

    def _reserved(
        self, paths: Mapping[str, RoutePath]
    ) -> dict[str, tuple[tuple[float, float], ...]]:
        """Each robot's reserved stretch (`TrafficView.reserved`): its route's samples from
        the first one it holds whole on to the last one before a sample it does not."""
        out = {}
        for rid, pa in paths.items():
            mine = self.held.get(rid)
            if mine is None or not len(mine[0]):
                continue
            whole = np.ones(len(pa.s.xy), dtype=bool)
            whole[pa.point[~pa.keys_in(mine[0])]] = False
            first = np.flatnonzero(whole)
            if not len(first):
                continue
            j0 = int(first[0])
            gaps = np.flatnonzero(~whole[j0:])
            j1 = j0 + (int(gaps[0]) - 1 if len(gaps) else len(whole) - 1 - j0)
            if j1 <= j0:
                continue
            corners = [int(c) for c in pa.s.corners if j0 < c <= j1]
            xy = pa.s.xy[[*corners, j1]]
            out[rid] = tuple((round(float(x), 2), round(float(y), 2)) for x, y in xy)
        return out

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
        self, agents: Sequence[Agent], paths: Mapping[str, RoutePath], occ: Mapping[str, IntArray]
    ) -> dict[str, list[str]]:
        """Per robot, the others whose disc, or route `SWEEP_M` on, touches a cell of its
        route, in the order of the agents (every other robot without `cull`). A robot's
        sweep (`_sweep`) lies within these cells, and so do the cells it stands on: a robot
        not among them is neither on the route (`_request`, `_blockers`) nor followed
        (`_follow`)."""
        ids = [a.id for a in agents]
        if not self.cull:
            return {i: list(self._near[i]) for i in ids}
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

    def _fleet_index(
        self,
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
    ) -> FleetIndex:
        """The decision's fleet indexed (`sim.traffic_index`), built the first time a rule
        asks for it in a decision."""
        if self._index is None:
            self._index = FleetIndex.build(
                by_id,
                ((a.x, a.y) for a in by_id.values()),
                {rid: (paths[rid].uniq, k) if rid in paths else (k,) for rid, k in occ.items()},
                {
                    rid: [(leg.x0, leg.y0, leg.x1, leg.y1) for leg in pa.agent.route]
                    for rid, pa in paths.items()
                },
            )
        return self._index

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

    def _disc(self, x: float, y: float) -> IntArray:
        keys, _ = cells.disc_cells(np.array([[x, y]]), self.disc_m, self.params.cell_m)
        out: IntArray = np.unique(keys)
        return out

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
            return {a.id: self._disc(a.x, a.y) for a in agents}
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

    def _prune(self, paths: Mapping[str, RoutePath]) -> None:
        """Keep of each robot's cells those still ahead of it, in the same direction."""
        for rid in list(self.held):
            pa = paths.get(rid)
            if pa is None:
                del self.held[rid]
                continue
            keys, ang = self.held[rid]
            idx, hit = lookup(pa.uniq, keys)
            keep = hit.copy()
            keep[hit] = least_gap(pa.ang[idx[hit]], pa.ang_out[idx[hit]], ang[hit]) < self._gap_rad
            self.held[rid] = (keys[keep], ang[keep])
        for rid in list(self._took):
            if rid not in self.held or not np.isin(self._took[rid], self.held[rid][0]).any():
                del self._took[rid]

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
                self._gap_rad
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
            conflict.append(pa.uniq[hit][gap >= self._gap_rad])
        return np.concatenate(conflict) if conflict else np.zeros(0, np.int64)

    def _request(
        self, pa: RoutePath, restricted: BoolArray, occ: Mapping[str, IntArray], t_s: float
    ) -> _Request | None:
        """The stretch `pa`'s robot must hold before it goes on: from its first restricted
        sample it does not hold to the next sample where it may stand (restricted for
        nobody, no robot on it), or to the end of what it sees of its route."""
        held_keys = self.held.get(pa.agent.id, (np.zeros(0, np.int64),))[0]
        # the cells under it are its own already: the others see it standing there
        missing = ~pa.keys_in(held_keys) & ~pa.keys_in(occ[pa.agent.id])
        not_held = np.zeros(len(pa.s.xy), dtype=bool)
        not_held[pa.point[missing]] = True
        todo = np.flatnonzero(restricted & not_held)
        if len(todo) == 0:
            return None
        j0 = int(todo[0])
        near = self._near[pa.agent.id]
        others = [occ[rid] for rid in self._touch[pa.agent.id]]
        taken = np.zeros(len(pa.s.xy), dtype=bool)
        if others:
            taken[pa.samples_touching(np.concatenate(others))] = True
        free = np.flatnonzero(~restricted[j0:] & ~taken[j0:])
        j1 = j0 + int(free[0]) if len(free) else len(pa.s.xy) - 1
        mine = pa.point <= j1
        want = np.unique(pa.keys[mine & missing])
        idx, _ = lookup(pa.uniq, want)
        along0 = float(pa.s.along_m[j0])
        hold_m = max(along0 - self.back_m, 0.0)
        theirs = [k for rid, (k, _) in self.held.items() if rid in near and len(k)]
        if hold_m > 0.0:
            # on a sample (the grid fixed to the leg), and never on cells another robot
            # holds: farther back, where none does
            blocked = np.zeros(len(pa.s.xy), dtype=bool)
            if theirs:
                blocked[pa.samples_touching(np.concatenate(theirs))] = True
            jh = int(np.searchsorted(pa.s.along_m, hold_m, side="right")) - 1
            while jh > 0 and blocked[jh]:
                jh -= 1
            hold_m = min(hold_m, float(pa.s.along_m[max(jh, 0)]))
        v = pa.agent.speed_mps
        # it can no longer stop short of them, with STOP_SPARE_M to spare: a robot creeping
        # onto its hold point can stop there (counted as unable, a stream through the aisle
        # went before a robot that had waited `starve_s` the other way: docs/traffic.md)
        urgent = j0 > 0 and hold_m + STOP_SPARE_M < v * v / (2 * self.nav.brake_mps2)
        return _Request(pa.agent.id, j0, j1, hold_m, urgent, want, pa.ang[idx], pa.ang_out[idx])

    def _due(self, pa: RoutePath, req: _Request) -> bool:
        """Whether the robot asks for the stretch now: it would reach it within
        `request_s`, or it is about to need to brake for it."""
        p = self.params
        v = pa.agent.speed_mps
        if req.urgent or req.j0 == 0:
            return True
        if req.hold_m <= v * v / (2 * self.nav.brake_mps2) + 2 * p.step_m + 1.0:
            return True
        return pa.agent.time_to(float(pa.s.along_m[req.j0]), p.cruise_mps) <= p.request_s

    @staticmethod
    def _ahead(pa: RoutePath, pb: RoutePath) -> bool:
        """Whether `pb`'s robot is in front of `pa`'s (in its direction of travel)."""
        a, b = pa.agent, pb.agent
        return (b.x - a.x) * math.cos(pa.heading) + (b.y - a.y) * math.sin(pa.heading) > 0.0

    def _conflict(
        self,
        req: _Request,
        keys: IntArray,
        ang: FloatArray,
        paths: Mapping[str, RoutePath] | None = None,
        other: str = "",
        own: IntArray | None = None,
    ) -> bool:
        """Whether `req` asks for one of the cells `keys` (sorted) in another direction.
        Given the paths and the `other` robot whose cells they are (its route's; or those
        it holds, `own` being the cells under it), only where the two discs come within
        reach of each other (`_close`): the cells of two routes side by side overlap well
        before the robots on them would."""
        if len(keys) == 0:
            return False
        idx, hit = lookup(keys, req.cells)
        if not hit.any():
            return False
        gap = least_gap(req.ang[hit], req.ang_out[hit], ang[idx[hit]])
        against = gap >= self._gap_rad
        if not against.any():
            return False
        if paths is None or other not in paths:
            return True
        return self._close(req, paths[req.rid], paths[other], req.cells[hit][against], own)

    def _close(
        self,
        req: _Request,
        pa: RoutePath,
        pb: RoutePath,
        shared: IntArray,
        own: IntArray | None = None,
        route: bool = True,
    ) -> bool:
        """Whether the disc of `pb`'s robot, on its route (unless not `route`) or where it
        stands, comes within `CLOSE_SPARE_M` of a disc of `req`'s robot (`pa`'s) on the
        samples of `req` that touch the cells `shared`: two discs apart by more keep the
        protective field between the chassis. Of cells it holds (`own`: then those under
        it), any that neither its route ahead nor its place explain (a route changed under
        a reservation) is a conflict whatever the distance."""
        shared = np.unique(shared)
        if own is not None and not (np.isin(shared, pb.uniq) | np.isin(shared, own)).all():
            return True
        mine = pa.samples_touching(shared)
        mine = mine[mine <= req.j1]
        if len(mine) == 0:
            return True
        theirs = pb.samples_touching(shared) if route else np.zeros(0, np.int64)
        pts = np.concatenate((pb.s.xy[theirs], [[pb.agent.x, pb.agent.y]]))
        d2 = ((pa.s.xy[mine][:, None, :] - pts[None, :, :]) ** 2).sum(axis=2)
        reach = 2 * self.disc_m + CLOSE_SPARE_M
        return bool(d2.min() < reach * reach)

    def _blockers(
        self,
        req: _Request,
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        static: set[str],
    ) -> list[str]:
        """The robots that hold, or stand on, a cell of `req` in another direction, and
        those ahead of its robot on its way that will need a cell of `req` in another
        direction: they go first (it cannot get there before them)."""
        out: list[str] = []
        near = self._near[req.rid]
        for rid, (keys, ang) in self.held.items():
            if rid in near and self._conflict(req, keys, ang, paths, rid, occ.get(rid)):
                out.append(rid)
        pa = paths[req.rid]
        for rid in self._touch[req.rid]:  # (neither on its stretch nor in front: the others)
            pb = paths.get(rid)
            if pb is None or rid in out:
                continue
            _, hit = lookup(occ[rid], req.cells)
            against = least_gap(req.ang[hit], req.ang_out[hit], pb.heading) >= self._gap_rad
            if (
                hit.any()
                and rid not in static
                and against.any()
                and self._close(req, pa, pb, req.cells[hit][against], route=False)
            ):
                out.append(rid)  # it stands on the stretch, going another way
            elif self._in_front(pa, pb, occ[rid], req.j1) and self._conflict(
                req, pb.uniq, pb.ang, paths, rid
            ):
                # one ahead going its way, that turns off across the stretch: a platoon
                # splits in its order, whoever has the smaller margin (standing still for
                # a while does not change that: it stands in the way all the same)
                out.append(rid)
        return out

    def _in_front(self, pa: RoutePath, pb: RoutePath, occ_b: IntArray, j1: int) -> bool:
        """Whether `pb`'s robot stands on `pa`'s route, in front of `pa`'s robot, up to
        sample `j1`, going the same way."""
        j = pa.first_touching(occ_b)
        return (
            j is not None
            and j <= j1
            and bool(cells.angle_gap(pb.heading, pa.s_heading(j)) < math.pi / 2)
            and self._ahead(pa, pb)
        )

    def _take_back(
        self,
        req: _Request,
        blockers: list[str],
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        static: set[str],
        by_id: Mapping[str, Agent],
        t_s: float,
    ) -> bool:
        """Re-order before entry: the grants of `blockers` are taken back for `req` when
        its robot has the smaller margin (by `reorder_s`), would be late waiting for them,
        and every one of them only holds the stretch (stands on none of it) and can still
        stop short of it. A grant got this way is not taken back in turn."""
        a = by_id[req.rid]
        p = self.params
        # a robot behind it on its way cannot pass it: what it holds across the way of
        # the one in front goes back whatever the margins
        heading = paths[req.rid].heading
        behind = all(
            b in paths
            and cells.angle_gap(paths[b].heading, heading) < math.pi / 2
            and paths[b].first_touching(occ[req.rid]) is not None
            for b in blockers
        )
        if a.margin_s is None and not behind:
            return False
        cut: list[str] = []
        wait = 0.0
        for b in blockers:
            pb = paths.get(b)
            if pb is None or b in self._took or b not in self.held:  # (`_took`: pruned)
                return False
            if not pb.agent.steerable:
                return False  # its base is released: it keeps what it holds
            if np.isin(occ[b], req.cells).any():
                return False  # it stands on the stretch
            if self._in_front(paths[req.rid], pb, occ[b], req.j1):
                return False  # it stands in the way there: it gets there first
            touching = pb.samples_touching(req.cells)
            if len(touching) == 0:
                return False
            # it must stop short of them, and short of an aisle on its way to them: inside
            # one, it would close it (one inside has entered: its grant stays). Behind the
            # robot that asks, it keeps the aisle: it cannot pass that robot, and the way
            # on is the first robot's (`_cut_behind`)
            j = int(touching[0])
            aisle = np.flatnonzero(self.narrow_of(pb.s)[: j + 1])
            if len(aisle) and not behind:
                j = int(aisle[0])
            room = float(pb.s.along_m[j]) - self.back_m
            v = pb.agent.speed_mps
            if room < v * v / (2 * self.nav.brake_mps2) + 2 * p.step_m + 0.5:
                return False  # it has entered, or can no longer stop short of it
            cut.append(b)
            release = self._release_of(b, req.cells, paths, self.yields, t_s, req.rid)
            wait = max(wait, release - t_s - a.time_to(req.hold_m, p.cruise_mps))
        # the margins compared are those without this wait (a waiting robot's margin
        # counts its wait already: the wait itself must not turn the order round)
        mine = self.yields.get(req.rid)
        counted = mine is not None and mine.waits and mine.for_robot in blockers
        own = (a.margin_s or 0.0) + (wait if counted else 0.0)
        if not behind and own - wait >= 0.0:
            return False  # it would not be late: first come, first served
        for b in blockers:
            m = by_id[b].margin_s
            if not behind and m is not None and m < own + p.reorder_s:
                return False
        before = {b: self.held[b] for b in cut}
        for b in cut:
            if behind:
                self._cut_behind(b, req, paths)
                continue
            # all it holds beyond where it can still stop goes back, not the contested
            # cells alone: what it keeps must not hold up the one it gave way to
            pb = paths[b]
            v = pb.agent.speed_mps
            reach = v * v / (2 * self.nav.brake_mps2) + self.back_m
            committed = np.unique(pb.keys[pb.s.along_m[pb.point] <= reach])
            keys, ang = self.held[b]
            keep = np.isin(keys, committed)
            self.held[b] = (keys[keep], ang[keep])
        if self._blockers(req, paths, occ, static):
            self.held.update(before)  # it would still be refused: nothing is taken back
            return False
        self._took[req.rid] = req.cells
        return True

    def _cut_behind(self, b: str, req: _Request, paths: Mapping[str, RoutePath]) -> None:
        """Robot `b`, behind `req`'s robot on its way, gives back what it holds from the
        first of `req`'s cells on its route: it keeps the stretch up to them (an aisle it is
        in stays closed to the other way), asks again for the rest once the robot in front
        has gone through, and never stands in its way in the meantime."""
        pb = paths[b]
        j = pb.first_touching(req.cells)
        keys, ang = self.held[b]
        if j is None:
            return
        before = np.unique(pb.keys[pb.point < j])
        keep = np.isin(keys, before) & ~np.isin(keys, req.cells)
        self.held[b] = (keys[keep], ang[keep])

    def _opposite(self, req: _Request, rid: str, paths: Mapping[str, RoutePath]) -> bool:
        """Whether robot `rid` holds or drives cells of `req` against its direction."""
        against = math.pi * 2 / 3
        keys, ang = self.held.get(rid, (np.zeros(0, np.int64), np.zeros(0)))
        idx, hit = lookup(keys, req.cells)
        if hit.any() and (least_gap(req.ang[hit], req.ang_out[hit], ang[idx[hit]]) > against).any():
            return True
        pb = paths.get(rid)
        if pb is None:
            return False
        idx, hit = lookup(pb.uniq, req.cells)
        if not hit.any():
            return False
        j = idx[hit]
        gap = pair_gap(req.ang[hit], req.ang_out[hit], pb.ang[j], pb.ang_out[j])
        return bool((gap > against).any())

    def _grant(self, req: _Request) -> None:
        keys, ang = self.held.get(req.rid, (np.zeros(0, np.int64), np.zeros(0)))
        k = np.concatenate((keys, req.cells))
        a = np.concatenate((ang, req.ang))
        order = np.argsort(k, kind="stable")
        k, a = k[order], a[order]
        keep = np.concatenate(([True], np.diff(k) != 0)) if len(k) else np.zeros(0, bool)
        self.held[req.rid] = (k[keep], a[keep])

    # ------------------------------------------------------------------ orders

    def _hold_at(self, pa: RoutePath, along_m: float) -> Hold:
        s = pa.s
        j = max(int(np.searchsorted(s.along_m, along_m, side="right") - 1), 0)
        extra = max(along_m - float(s.along_m[j]), 0.0)
        tx, ty = s.tangent[j]
        return Hold(
            int(s.leg[j]),
            float(s.s_on_leg[j]) + extra,
            float(s.xy[j, 0] + tx * extra),
            float(s.xy[j, 1] + ty * extra),
        )

    def _zone(
        self, pa: RoutePath, j0: int, j1: int
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        xy = pa.s.xy
        return (float(xy[j0, 0]), float(xy[j0, 1])), (float(xy[j1, 0]), float(xy[j1, 1]))

    def _mouth(self, pa: RoutePath, req: _Request, t_s: float) -> Yield:
        """Short of a stretch not asked for yet: the robot goes on until it asks."""
        return Yield(
            pa.agent.id,
            "",
            self._hold_at(pa, req.hold_m),
            self._zone(pa, req.j0, req.j1),
            "reserve",
            t_s,
            t_s,
            "the stretch ahead is not reserved yet",
        )

    def _release_of(
        self,
        rid: str,
        cells_: IntArray,
        paths: Mapping[str, RoutePath],
        prev: Mapping[str, Yield],
        t_s: float,
        asker: str,
    ) -> float:
        """[s] world time robot `rid` is predicted to have left `cells_`: when it has driven
        past the last of its samples that touches them, after its own wait if it waits."""
        pb = paths.get(rid)
        if pb is None:
            return t_s
        j = pb.last_touching(cells_)
        out_m = float(pb.s.along_m[j]) if j is not None else 0.0
        out_m += 2 * self.disc_m
        cruise = self.params.cruise_mps
        release = t_s + pb.agent.time_to(out_m, cruise)
        mine = prev.get(rid)
        if mine is not None and mine.waits and mine.release_s > t_s and mine.for_robot != asker:
            release = max(release, mine.release_s + out_m / cruise)
        return release

    def _refused(
        self,
        req: _Request,
        blockers: list[str],
        paths: Mapping[str, RoutePath],
        prev: Mapping[str, Yield],
        t_s: float,
    ) -> Yield:
        pa = paths[req.rid]
        releases = {b: self._release_of(b, req.cells, paths, prev, t_s, req.rid) for b in blockers}
        first = max(blockers, key=lambda b: (releases[b], b))
        head_on = any(self._opposite(req, b, paths) for b in blockers)
        narrow = bool(self.narrow_of(pa.s)[req.j0 : req.j1 + 1].any())
        what = "the aisle" if narrow else "the crossing" if not head_on else "the stretch"
        return Yield(
            req.rid,
            first,
            self._hold_at(pa, req.hold_m),
            self._zone(pa, req.j0, req.j1),
            "head_on" if head_on else "crossing",
            t_s,
            releases[first],
            f"{what} ahead is held by {', '.join(sorted(blockers))}",
        )

    def _follow(
        self,
        pa: RoutePath,
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        sweep: Mapping[str, IntArray],
        static: set[str],
        prev: Mapping[str, Yield],
        t_s: float,
        by_id: Mapping[str, Agent],
    ) -> _Follow | None:
        """The hold behind the first robot on `pa`'s route ahead (not one it bypasses): one
        in front of it whose disc or route `SWEEP_M` on touches `pa`'s route, or a robot
        without a mission standing on it (not yet an obstacle to bypass)."""
        a = pa.agent
        c, s = math.cos(pa.heading), math.sin(pa.heading)
        best: tuple[int, str] | None = None
        for rid in self._touch[a.id]:  # (a sweep that touches no cell of its route: the others)
            if rid in static or rid in self.refuges:
                continue  # (a refuge is off the others' routes: it comes back when clear)
            pb = paths.get(rid)
            b = pb.agent if pb is not None else by_id[rid]
            if (b.x - a.x) * c + (b.y - a.y) * s <= 0.0:
                continue  # behind it, or beside it
            touching = pa.first_touching(sweep[rid] if pb is not None else occ[rid])
            if touching is None or (best is not None and touching >= best[0]):
                continue
            if pb is not None and self._leads(pa, pb, sweep, prev):
                continue  # each is ahead of the other (routes that merge): a goes first
            best = (touching, rid)
        if best is None:
            return None
        j, rid = best
        along = max(float(pa.s.along_m[j]) - self.back_m, 0.0)
        if rid not in paths:  # without a mission: it stands in the way for now
            release = t_s + self.params.static_after_s
            order = self._short_of(pa, by_id[rid], j, along, release, "stands in its way", t_s)
            return _Follow(along, order)
        pb = paths[rid]
        # one going its way (away from it, at a corner too) is followed; one coming at it
        # stands in its way
        same = bool(cells.angle_gap(pb.heading, pa.s_heading(j)) < math.pi / 2)
        idx, hit = lookup(pa.uniq, occ[rid])
        if not same and hit.any():  # where it stands, `pa`'s route passes its way
            i = idx[hit]
            same = bool((least_gap(pa.ang[i], pa.ang_out[i], pb.heading) < math.pi / 2).any())
        release = self._release_of(rid, occ[rid], paths, prev, t_s, a.id)
        order = Yield(
            a.id,
            rid,
            self._hold_at(pa, along),
            ((float(pa.s.xy[j, 0]), float(pa.s.xy[j, 1])), (pb.agent.x, pb.agent.y)),
            "follow" if same else "head_on",
            t_s,
            release,
            f"behind {rid}" if same else f"{rid} stands in its way",
        )
        return _Follow(along, order)

    @staticmethod
    def _sweep(pa: RoutePath, disc: IntArray, hold_m: float) -> IntArray:
        """The cells of the robot's disc and, while it drives, of its route's discs
        `SWEEP_M` on (not past `hold_m` along it, where its order holds it)."""
        a = pa.agent
        if a.yielding or a.speed_mps < ON_ITS_WAY_MPS:
            return disc
        near = pa.keys[pa.s.along_m[pa.point] <= min(SWEEP_M, hold_m)]
        out: IntArray = np.union1d(disc, near)
        return out

    @staticmethod
    def _leads(
        pa: RoutePath, pb: RoutePath, sweep: Mapping[str, IntArray], prev: Mapping[str, Yield]
    ) -> bool:
        """Whether `pa`'s robot goes before `pb`'s though `pb`'s is ahead of it: when `pa`'s
        is just as much ahead of `pb`'s (two routes that merge, the robots side by side), the
        one the last decision let lead keeps the lead, else the one with the smaller margin
        (`_priority`): never each behind the other."""
        a, b = pa.agent, pb.agent
        cb, sb = math.cos(pb.heading), math.sin(pb.heading)
        if (a.x - b.x) * cb + (a.y - b.y) * sb <= 0.0 or pb.first_touching(sweep[a.id]) is None:
            return False
        before_a, before_b = prev.get(a.id), prev.get(b.id)
        if before_b is not None and before_b.kind == "follow" and before_b.for_robot == a.id:
            return True
        if before_a is not None and before_a.kind == "follow" and before_a.for_robot == b.id:
            return False
        return _priority(a) < _priority(b)

    # ------------------------------------------------------------------ refuges

    def _send_aside(
        self,
        out: Mapping[str, Yield],
        refused: Mapping[str, list[str]],
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
        t_s: float,
    ) -> None:
        """A robot refused because another stands on its stretch, that other waiting
        itself (a swap of ends): that other goes to a refuge, if the map has one."""
        kept: set[str] = set()
        for rid in sorted(out, key=lambda r: _priority(by_id[r])):
            if rid in self.refuges or rid in kept:
                continue
            y = out[rid]
            blockers = refused.get(rid, [y.for_robot] if y.kind == "head_on" else [])
            lead = out.get(y.for_robot) if y.for_robot else None
            if y.kind == "follow" and lead is not None and lead.for_robot == rid:
                # it follows a robot that waits for it, face to face: at an aisle's mouth,
                # the one outside waiting to go in stands on the way out of the one inside
                blockers = [y.for_robot]
            pa = paths.get(rid)
            if pa is None:
                continue
            for b in blockers:
                other = out.get(b)
                agent = by_id.get(b)
                if agent is None or b in self.refuges or b in kept or other is None:
                    continue
                if not other.waits or agent.speed_mps > ON_ITS_WAY_MPS:
                    continue  # it is on its way: it will leave
                if len(pa.samples_touching(occ[b])) == 0:
                    continue  # it does not stand in the way
                spot = self._refuge(agent, paths, occ, by_id)
                if spot is not None:
                    self.refuges[b] = spot
                    kept.add(rid)

    def _clear_the_way(
        self,
        out: dict[str, Yield],
        at: dict[str, float],
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
        t_s: float,
    ) -> dict[str, set[str]]:
        """A robot without a mission standing on another's route ahead (on its goal, say)
        moves to a refuge beside it; it stays there until it gets a mission. Not for a robot
        in a refuge or on its way back from one: it comes back onto its route where the way
        is clear, and the idle robot would cross its way back. The robot it makes room for
        holds short of it meanwhile (it must not drive at, or round, a robot on its way
        aside). Returns, per robot, those making room for it."""
        making_room: dict[str, set[str]] = {}
        # one on its way to its refuge goes on there, and the other keeps holding short
        # of it, until it has arrived (or got a mission, or the other no longer comes)
        for bid, (rid, dest) in list(self.clearing.items()):
            b = by_id.get(bid)
            pa = paths.get(rid)
            if b is None or b.route or pa is None or math.dist((b.x, b.y), dest) < 0.2:
                del self.clearing[bid]
                continue
            touching = pa.samples_touching(occ[bid])
            if len(touching) == 0:
                del self.clearing[bid]
                continue
            self._make_room(out, at, pa, b, int(touching[0]), dest, t_s)
            making_room.setdefault(rid, set()).add(bid)
        idle = [
            a
            for a in by_id.values()
            if not a.route and a.speed_mps < ON_ITS_WAY_MPS and a.id not in self.clearing
        ]
        if not idle:
            return making_room
        ahead = self.params.request_s * self.params.cruise_mps + 2 * self.disc_m
        on_route = [r for r in paths if r not in self.refuges and r not in self.rejoining]
        for b in idle:
            near = self._near[b.id]
            for rid in sorted(
                (r for r in on_route if r in near), key=lambda r: _priority(by_id[r])
            ):
                pa = paths[rid]
                touching = pa.samples_touching(occ[b.id])
                if len(touching) == 0 or pa.s.along_m[touching[0]] > ahead:
                    continue
                spot = self._refuge(b, paths, occ, by_id)
                if spot is None:
                    break
                self.clearing[b.id] = (rid, spot)
                self._make_room(out, at, pa, b, int(touching[0]), spot, t_s)
                making_room.setdefault(rid, set()).add(b.id)
                break
        return making_room

    @staticmethod
    def _clear_order(b: Agent, rid: str, spot: tuple[float, float], t_s: float) -> Yield:
        """`b`, without a mission, goes to `spot` out of the way of `rid`."""
        return Yield(
            b.id,
            rid,
            Hold(0, 0.0, b.x, b.y),
            ((b.x, b.y), spot),
            "clear",
            t_s,
            t_s,
            f"it stands in the way of {rid}: it makes room",
            spot,
        )

    def _make_room(
        self,
        out: dict[str, Yield],
        at: dict[str, float],
        pa: RoutePath,
        b: Agent,
        j: int,
        spot: tuple[float, float],
        t_s: float,
    ) -> None:
        """The orders of one robot without a mission making room: it goes to `spot`, and
        `pa`'s robot holds short of its route's sample `j`, the first that touches it."""
        rid = pa.agent.id
        out[b.id] = self._clear_order(b, rid, spot, t_s)
        along = max(float(pa.s.along_m[j]) - self.back_m, 0.0)
        if along < at.get(rid, math.inf):
            release = t_s + math.dist((b.x, b.y), spot) / self.params.cruise_mps
            out[rid] = self._short_of(pa, b, j, along, release, "makes room for it", t_s)
            at[rid] = along

    def _short_of(
        self, pa: RoutePath, b: Agent, j: int, along: float, release_s: float, why: str, t_s: float
    ) -> Yield:
        """`pa`'s robot holds at `along` [m], short of `b`, which stands on its route from
        sample `j` on ("<b> <why>")."""
        return Yield(
            pa.agent.id,
            b.id,
            self._hold_at(pa, along),
            ((float(pa.s.xy[j, 0]), float(pa.s.xy[j, 1])), (b.x, b.y)),
            "head_on",
            t_s,
            release_s,
            f"{b.id} {why}",
        )

    def _wait_here(self, pa: RoutePath, other: str, reason: str, t_s: float) -> Yield:
        """`pa`'s robot waits where it is for `other` (aside, or to go aside)."""
        return Yield(
            pa.agent.id,
            other,
            self._hold_at(pa, 0.0),
            self._zone(pa, 0, 0),
            "head_on",
            t_s,
            t_s + self.params.static_after_s,
            reason,
        )

    def _refuge(
        self,
        agent: Agent,
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
    ) -> tuple[float, float] | None:
        """`_find_refuge`, looked for once per robot while the cells held stay as they are
        (the refuges of one decision: many robots may ask for the same one to go aside).
        None for a robot that cannot go aside (`Agent.steerable`)."""
        if not agent.steerable:
            return None
        if not self.cull:
            return self._find_refuge(agent, paths, occ, by_id)
        if agent.id not in self._spots:
            self._spots[agent.id] = self._find_refuge(agent, paths, occ, by_id)
        return self._spots[agent.id]

    def _find_refuge(
        self,
        agent: Agent,
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
    ) -> tuple[float, float] | None:
        """The nearest free spot beside `agent` that no other route, reservation or robot
        needs, reachable in a straight line that keeps its disc clear of every other
        robot's; None when there is none. One without a mission that has none within
        reach goes first to a point (`_way_to_refuge`) from which one is: that point is
        its refuge for now, and the next decision finds it the rest of the way."""
        pa = paths.get(agent.id)
        heading = pa.heading if pa is not None else 0.0
        limit = self.params.refuge_m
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
        area = self._refuge_area(agent, paths, occ, by_id, reach)
        spot = self._free_spot(here, heading, options, area)
        if spot is not None or pa is not None:
            return spot
        return self._way_to_refuge(here, options, area)

    def _way_to_refuge(
        self,
        here: tuple[float, float],
        options: Sequence[tuple[float, float, float]],
        area: _RefugeArea,
    ) -> tuple[float, float] | None:
        """For one without a mission with no refuge in a straight line (one robot in the
        refuge beside it, another behind it on the route it stands on): the nearest point
        within `refuge_m` it can drive to in a straight line from which one is, as
        `_free_spot` judges both lines; on that point it may stand on others' routes for a
        moment, never under their discs, nor in their held cells unless it stands in them
        already (on the goal of the robot behind it, in what that one holds). None when
        there is none."""
        for _, ds, de in options:
            via = (here[0] + ds, here[1] + de)
            if not self._reachable(here, via, area) or self._on_others(via, area):
                continue
            if self._free_spot(via, 0.0, options, area) is not None:
                return via
        return None

    def _refuge_area(
        self,
        agent: Agent,
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
        reach_m: float,
    ) -> _RefugeArea:
        """What a refuge of `agent` within `reach_m` [m] of it must keep clear of."""
        apart = 2 * self.disc_m + self.params.cell_m
        index = self._fleet_index(paths, occ, by_id) if self.cull else None
        # what the others hold lies on their routes (`_prune`, `_grant`), but it is asked
        # for all the same: held cells are few
        held = [k for rid, (k, _) in self.held.items() if rid != agent.id and len(k)]
        discs = [k for rid, k in occ.items() if rid != agent.id]
        busy = list(held)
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
        mine = occ.get(agent.id, self._disc(agent.x, agent.y))
        crossing = [k for k in held if not np.isin(mine, k).any()]
        return _RefugeArea(
            agent.id,
            apart,
            index,
            cells_of(busy),
            cells_of(crossing + discs),
            ends,
            np.array([(b.x, b.y) for b in close], dtype=float).reshape(-1, 2),
        )

    def _free_spot(
        self,
        here: tuple[float, float],
        heading: float,
        options: Sequence[tuple[float, float, float]],
        area: _RefugeArea,
    ) -> tuple[float, float] | None:
        """The first of `options` ((distance, along, beside) [m] in the frame at `here`
        turned by `heading`) that is free of fixtures, of the others' routes, held cells
        and discs, and reachable from `here` (`_reachable`)."""
        c, s = math.cos(heading), math.sin(heading)
        room = self.radius_m + self.nav.clearance_m
        for _, ds, de in options:
            x = here[0] + c * ds - s * de
            y = here[1] + s * ds + c * de
            if not self.fab_map.is_free(x, y, room):
                continue
            if len(area.ends) and to_segments(x, y, area.ends).min() < area.apart_m:
                continue
            disc = self._disc(x, y)
            if np.isin(disc, area.taken).any():
                continue
            if area.index is not None and area.index.taken_by_others(disc, area.robot):
                continue
            if not self._reachable(here, (x, y), area):
                continue
            return (x, y)
        return None

    def _reachable(
        self, here: tuple[float, float], there: tuple[float, float], area: _RefugeArea
    ) -> bool:
        """Whether a robot at `here` can drive straight to `there`: a free line on the map
        that comes no nearer another robot than `apart_m`, or than it is now."""
        if not self.fab_map.is_free(there[0], there[1], self.radius_m + self.nav.clearance_m):
            return False
        if not self.fab_map.segment_is_free(here, there, self.radius_m):
            return False
        if not len(area.near):
            return True
        p = np.array(here)
        keep = np.minimum(area.apart_m, np.hypot(*(area.near - p).T) - 1e-6)
        return not bool((segment_distance(p, np.array(there), area.near) < keep).any())

    def _on_others(self, xy: tuple[float, float], area: _RefugeArea) -> bool:
        """Whether a disc at `xy` would stand where others stand, or in cells they hold
        where it does not stand already."""
        return bool(np.isin(self._disc(*xy), area.under).any())

    def _rejoin(
        self,
        pa: RoutePath,
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
        going: Mapping[str, FloatArray],
    ) -> tuple[float | None, str]:
        """(along [m] `pa`'s route, "") the first point it may go back to from where it
        stands aside, in a straight line that keeps its disc clear of every other robot's
        and of the ways back of those sent back before in this decision (`going`: by
        robot, points from where it stands to where it goes back); (None, the nearest
        robot in the way) when there is none: it stays aside."""
        a = pa.agent
        if self.cull:
            index = self._fleet_index(paths, occ, by_id)
            near = [by_id[r] for r in index.robots_near(a.x, a.y, 15.0, a.id)]
        else:
            near = [
                b
                for b in by_id.values()
                if b.id != a.id and math.hypot(b.x - a.x, b.y - a.y) < 15.0
            ]
        ways = [(rid, pts) for rid, pts in going.items() if rid != a.id]
        if not near and not ways:
            return 0.0, ""
        who = [b.id for b in near] + [rid for rid, pts in ways for _ in range(len(pts))]
        others = np.array([(b.x, b.y) for b in near] + [tuple(p) for _, pts in ways for p in pts])
        room = 2 * self.disc_m
        for j in range(len(pa.s.xy)):
            d = segment_distance(np.array([a.x, a.y]), pa.s.xy[j], others)
            if d.min() >= room:
                return float(pa.s.along_m[j]), ""
        d = np.hypot(others[:, 0] - a.x, others[:, 1] - a.y)
        return None, who[int(np.argmin(d))]

    @staticmethod
    def _along_of(pa: RoutePath, hold: Hold) -> float:
        """[m] along `pa`'s route: where `hold` is (0 behind it, inf beyond what it sees)."""
        if len(pa.s.leg) == 0:
            return math.inf
        on = np.flatnonzero(pa.s.leg == hold.leg)
        if len(on) == 0:
            return 0.0 if hold.leg < int(pa.s.leg[0]) else math.inf
        k = int(on[np.argmin(np.abs(pa.s.s_on_leg[on] - hold.s_m))])
        return float(pa.s.along_m[k])

    def _with_refuges(
        self,
        out: dict[str, Yield],
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
        t_s: float,
    ) -> dict[str, Yield]:
        """The refuges into the orders: a robot sent aside waits there while it is refused;
        once granted it goes back onto its route where that is clear of the others."""
        for rid in list(self.refuges):
            pa = paths.get(rid)
            y = out.get(rid)
            spot = self.refuges[rid]
            agent = by_id.get(rid)
            if pa is None or agent is None:
                del self.refuges[rid]
                continue
            near = math.hypot(agent.x - spot[0], agent.y - spot[1]) <= self.params.refuge_m + 1
            if y is not None and y.waits and y.kind != "follow" and near:
                out[rid] = _replace(y, refuge=spot, reason=y.reason + "; aside")
                # gone aside, it holds nothing of its route: it asks again to go back
                if rid in self.held:
                    keys, ang = self.held[rid]
                    keep = np.isin(keys, occ[rid])
                    self.held[rid] = (keys[keep], ang[keep])
                continue
            del self.refuges[rid]
            if off_route(agent) > OFF_ROUTE_M:
                self.rejoining.add(rid)
        self._spots = {}  # (robots gone aside hold less)
        # the ways back of those sent back before in this decision: two robots aside do
        # not go back onto one point together (two bound for one goal did, and touched)
        going: dict[str, FloatArray] = {}
        prev = self.yields

        def turn(r: str) -> tuple[bool, float, str]:
            # one already driving back onto its route goes on first: the ways back of the
            # others keep clear of its way (two robots aside bound for the same point went
            # back in turn, the first still on its way when the second was sent, again and
            # again, and came 0.07 m apart)
            a = by_id.get(r)
            if a is None:
                return (True, 0.0, r)
            y = prev.get(r)
            back = y is not None and y.kind == "rejoin" and a.speed_mps > ON_ITS_WAY_MPS
            return (not back, *_priority(a))

        for rid in sorted(self.rejoining, key=turn):
            pa = paths.get(rid)
            if pa is None or off_route(pa.agent) < OFF_ROUTE_M:
                self.rejoining.discard(rid)
                continue
            along, blocker = self._rejoin(pa, paths, occ, by_id, going)
            y = out.get(rid)
            if (
                along is not None
                and y is not None
                and y.waits
                and self._along_of(pa, y.hold) < along
            ):
                # its order holds it short of the first clear way back (behind one that
                # stands where it would go back): it stays aside; otherwise it goes back
                # where that is clear (not where it left its route), and waits there
                along, blocker = None, y.for_robot
            if along is None:  # no way back clear of the others: it waits aside
                b = by_id.get(blocker)
                if b is not None and not b.route and blocker not in self.clearing:
                    # one without a mission stands in its way back: it makes room
                    dest = self._refuge(b, paths, occ, by_id)
                    if dest is not None:
                        self.clearing[blocker] = (rid, dest)
                        out[blocker] = self._clear_order(b, rid, dest, t_s)
                reason = f"{blocker} stands where it would go back onto its route"
                out[rid] = self._wait_here(pa, blocker, reason, t_s)
                pb = paths.get(blocker)
                # of two aside that stand in each other's way back (bound for one point,
                # each its route through the other), the one that goes first waits where
                # it is and only the other goes aside again (both went, again and again,
                # and came back together, 0.07 m apart)
                aside_too = blocker in self.rejoining or blocker in self.refuges
                first = aside_too and turn(rid) < turn(blocker)
                if not first and pb is not None and pb.first_touching(occ[rid]) is not None:
                    # half way back, it stands in the way of the robot it waits for (its
                    # lasers stopped it there, and that robot's lasers stop for it): it goes
                    # aside again, so that one can pass
                    aside = self._refuge(pa.agent, paths, occ, by_id)
                    if aside is not None:
                        self.rejoining.discard(rid)
                        self.refuges[rid] = aside
                        out[rid] = _replace(out[rid], refuge=aside, reason=reason + "; aside")
                continue
            hold = self._hold_at(pa, along)
            going[rid] = np.linspace((pa.agent.x, pa.agent.y), (hold.x, hold.y), 12)
            out[rid] = Yield(
                rid,
                "",
                hold,
                self._zone(pa, 0, 0),
                "rejoin",
                t_s,
                t_s,
                "back onto its route from a refuge",
            )
        return out

    # ------------------------------------------------------------------ cycles

    def _cycles(
        self,
        out: dict[str, Yield],
        paths: Mapping[str, RoutePath],
        occ: Mapping[str, IntArray],
        by_id: Mapping[str, Agent],
        t_s: float,
    ) -> list[Deadlock]:
        """Robots waiting for each other in a ring (no rule lets that happen unless routes
        change under reservations made): the standing robot of the ring with the largest
        margin goes to a refuge. Each ring is reported once."""
        # one making room (`clear`) goes aside for the other: it does not wait for it
        waits = {rid: y.for_robot for rid, y in out.items() if y.waits and y.kind != "clear"}
        for a in by_id.values():  # and those its lasers stopped for a robot, with no order
            if a.id in paths and a.id not in waits and a.waiting_for in by_id:
                waits[a.id] = str(a.waiting_for)
        ring = _cycle(waits)
        found: list[Deadlock] = []
        if ring is None or any(by_id[r].speed_mps > ON_ITS_WAY_MPS for r in ring):
            return found  # a ring with a robot on its way is a queue that moves
        key = tuple(sorted(ring))
        if any(r in self.refuges for r in ring):
            return found
        if t_s - self._rings.get(key, -math.inf) < RING_RETRY_S:
            return found
        self._rings[key] = t_s
        go = ""
        for rid in sorted(ring, key=lambda r: _priority(by_id[r]), reverse=True):
            agent = by_id[rid]
            if rid in self.refuges:
                go = rid
                break
            if agent.speed_mps > ON_ITS_WAY_MPS:
                continue
            spot = self._refuge(agent, paths, occ, by_id)
            if spot is not None:
                self.refuges[rid] = spot
                go = rid
                pa = paths.get(rid)
                y = out.get(rid)
                if pa is not None and (y is None or not y.waits):
                    # stopped by its lasers alone: an order to wait, which the refuge joins
                    other = waits[rid]
                    reason = f"{other} and it wait for each other: it makes room"
                    out[rid] = self._wait_here(pa, other, reason, t_s)
                break
        found.append(Deadlock(tuple(ring), t_s, go))
        return found

    # ------------------------------------------------------------------ geometry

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
            s0 = min(max(agent.s_m, 0.0), length) if k == 0 else 0.0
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
        """(n,) whether each sample is in a narrow stretch (looked up once per sampling: it
        costs a look at the map per leg the first time, so only head-on meetings ask)."""
        if samples.narrow is None:
            out = np.zeros(len(samples.xy), dtype=bool)
            for leg in samples.legs_sampled:
                mask = samples.leg == leg.index
                out[mask] = self._narrow_at(leg, samples.s_on_leg[mask])
            samples.narrow = out
        return samples.narrow

    def _narrow_at(self, leg: RouteLeg, s: FloatArray) -> BoolArray:
        """Whether, at each `s` along `leg`, neither side leaves room to bypass a robot
        standing on the route (computed once per leg, from the map)."""
        key = (leg.x0, leg.y0, leg.x1, leg.y1)
        table = self._narrow.get(key)
        step = self.params.step_m
        if table is None:
            length = leg.length_m
            heading = math.atan2(leg.y1 - leg.y0, leg.x1 - leg.x0)
            half = self.robot.length_m / 2
            grid = np.arange(0.0, length + step, step)
            table = np.zeros(len(grid))
            ch, sh = math.cos(heading), math.sin(heading)
            for k in range(0, len(grid), NARROW_CHUNK):
                g = grid[k : k + NARROW_CHUNK]
                rects = None
                if self.cull:
                    # only the fixtures that may come within the room a bypass needs of
                    # these windows: a side clearer than that is clear whatever lies beyond
                    mid = (float(g[0]) + float(g[-1])) / 2
                    reach = (float(g[-1]) - float(g[0])) / 2 + half + self.bypass_room_m + 1.0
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
            self._narrow[key] = table
        i = np.clip(np.rint(s / step).astype(int), 0, len(table) - 1)
        out: BoolArray = table[i] < self.bypass_room_m
        return out


@dataclass(frozen=True, slots=True)
class _Follow:
    hold_along: float  # [m] along the follower's route
    order: Yield


def _replace(y: Yield, **changes: object) -> Yield:
    return dataclasses.replace(y, **changes)  # type: ignore[arg-type]


def _priority(a: Agent) -> tuple[float, str]:
    """Who goes first: the smaller margin, then the smaller id. No mission: last."""
    return (a.margin_s if a.margin_s is not None else math.inf, a.id)


def _cycle(waits: Mapping[str, str]) -> list[str] | None:
    """A ring in the graph robot → the robot it waits for, or None."""
    for start in sorted(waits):
        seen: list[str] = []
        node: str | None = start
        while node is not None and node not in seen:
            seen.append(node)
            node = waits.get(node)
        if node is not None:
            return seen[seen.index(node) :]
    return None
