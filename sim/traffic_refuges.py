"""The refuges: robots sent beside their route to let others pass (a swap of ends, a ring of
waits), robots without a mission making room, and their way back onto their routes."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Protocol

import numpy as np

from sim.fabmap import FabMap
from sim.traffic_orders import ON_ITS_WAY_MPS, clear_order, replace, short_of, wait_here
from sim.traffic_paths import (
    Decision,
    FloatArray,
    IntArray,
    RoutePath,
    Sizes,
    along_of,
    hold_at,
    off_route,
    zone,
)
from sim.traffic_spots import Held, SpotFinder
from sim.traffic_types import Agent, Yield

OFF_ROUTE_M = 0.15  # [m] farther than this from its leg's line, a robot is off its route
ARRIVED_M = 0.2  # [m] one making room this near its refuge has arrived


class Holdings(Protocol):
    """The cells held (`sim.traffic_grants.Grants`), as the refuges ask and give them."""

    @property
    def held(self) -> Held: ...

    def keep_only(self, rid: str, cells_: IntArray) -> None: ...


class Refuges:
    """The robots aside and on their way there or back: the one owner of who is where."""

    def __init__(self, fab_map: FabMap, sizes: Sizes) -> None:
        self.sizes = sizes
        self.finder = SpotFinder(fab_map, sizes)
        self.refuges: dict[str, tuple[float, float]] = {}  # robots sent aside, and where
        # [m] how far from its refuge a robot sent aside may be and still go there
        self.reach: dict[str, float] = {}
        # robots sent to a refuge behind them, out of an aisle, until back on their routes:
        # the route the rules see of one begins where it stands (`Traffic._sample`)
        self.backed: set[str] = set()
        self.rejoining: set[str] = set()  # robots on their way back from a refuge
        # robots without a mission on their way to a refuge: for whom, and where to
        self.clearing: dict[str, tuple[str, tuple[float, float]]] = {}
        # the refuges looked for since the cells held last changed (`refuge`)
        self.spots: dict[str, tuple[float, float] | None] = {}

    def refuge(self, agent: Agent, d: Decision, held: Held) -> tuple[float, float] | None:
        """`SpotFinder.find`, looked for once per robot while the cells held stay as they
        are (the refuges of one decision: many robots may ask for the same one to go
        aside). None for a robot that cannot go aside (`Agent.steerable`)."""
        if not agent.steerable:
            return None
        if not d.cull:
            return self.finder.find(agent, d, held)
        if agent.id not in self.spots:
            self.spots[agent.id] = self.finder.find(agent, d, held)
        return self.spots[agent.id]

    def send(self, agent: Agent, spot: tuple[float, float]) -> None:
        """`agent`'s robot goes aside to `spot` (from as far as it stands from it now)."""
        self.refuges[agent.id] = spot
        self.reach[agent.id] = math.dist((agent.x, agent.y), spot) + 1.0
        if self.reach[agent.id] > self.sizes.params.refuge_m + 2.0:
            self.backed.add(agent.id)

    def send_aside(
        self, out: Mapping[str, Yield], refused: Mapping[str, list[str]], d: Decision, held: Held
    ) -> None:
        """A robot refused because another stands on its stretch, that other waiting
        itself (a swap of ends): that other goes to a refuge, if the map has one."""
        self.spots = {}
        kept: set[str] = set()
        for rid in sorted(out, key=lambda r: d.by_id[r].priority()):
            if rid in self.refuges or rid in kept:
                continue
            y = out[rid]
            blockers = refused.get(rid, [y.for_robot] if y.kind == "head_on" else [])
            lead = out.get(y.for_robot) if y.for_robot else None
            if y.kind == "follow" and lead is not None and lead.for_robot == rid:
                # it follows a robot that waits for it, face to face: at an aisle's mouth,
                # the one outside waiting to go in stands on the way out of the one inside
                blockers = [y.for_robot]
            pa = d.paths.get(rid)
            if pa is None:
                continue
            for b in blockers:
                other = out.get(b)
                agent = d.by_id.get(b)
                if agent is None or b in self.refuges or b in kept or other is None:
                    continue
                if not other.waits or agent.speed_mps > ON_ITS_WAY_MPS:
                    continue  # it is on its way: it will leave
                if len(pa.samples_touching(d.occ[b])) == 0:
                    continue  # it does not stand in the way
                spot = self.refuge(agent, d, held)
                if spot is not None:
                    self.send(agent, spot)
                    kept.add(rid)

    def clear_the_way(
        self, out: dict[str, Yield], at: dict[str, float], d: Decision, held: Held
    ) -> dict[str, set[str]]:
        """A robot without a mission standing on another's route ahead (on its goal, say)
        moves to a refuge beside it; it stays there until it gets a mission. Not for a robot
        in a refuge or on its way back from one: it comes back onto its route where the way
        is clear, and the idle robot would cross its way back. The robot it makes room for
        holds short of it meanwhile (it must not drive at, or round, a robot on its way
        aside). Returns, per robot, those making room for it."""
        making_room: dict[str, set[str]] = {}
        paths, occ, by_id = d.paths, d.occ, d.by_id
        # one on its way to its refuge goes on there, and the other keeps holding short
        # of it, until it has arrived (or got a mission, or the other no longer comes)
        for bid, (rid, dest) in list(self.clearing.items()):
            b = by_id.get(bid)
            pa = paths.get(rid)
            if b is None or b.route or pa is None or math.dist((b.x, b.y), dest) < ARRIVED_M:
                del self.clearing[bid]
                continue
            touching = pa.samples_touching(occ[bid])
            if len(touching) == 0:
                del self.clearing[bid]
                continue
            self._make_room(out, at, pa, b, int(touching[0]), dest, d.t_s)
            making_room.setdefault(rid, set()).add(bid)
        idle = [
            a
            for a in by_id.values()
            if not a.route and a.speed_mps < ON_ITS_WAY_MPS and a.id not in self.clearing
        ]
        if not idle:
            return making_room
        p = self.sizes.params
        ahead = p.request_s * p.cruise_mps + 2 * self.sizes.disc_m
        on_route = [r for r in paths if r not in self.refuges and r not in self.rejoining]
        for b in idle:
            near = d.near[b.id]
            for rid in sorted(
                (r for r in on_route if r in near), key=lambda r: by_id[r].priority()
            ):
                pa = paths[rid]
                touching = pa.samples_touching(occ[b.id])
                if len(touching) == 0 or pa.s.along_m[touching[0]] > ahead:
                    continue
                spot = self.refuge(b, d, held)
                if spot is None:
                    break
                self.clearing[b.id] = (rid, spot)
                self._make_room(out, at, pa, b, int(touching[0]), spot, d.t_s)
                making_room.setdefault(rid, set()).add(b.id)
                break
        return making_room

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
        out[b.id] = clear_order(b, rid, spot, t_s)
        along = max(float(pa.s.along_m[j]) - self.sizes.back_m, 0.0)
        if along < at.get(rid, math.inf):
            release = t_s + math.dist((b.x, b.y), spot) / self.sizes.params.cruise_mps
            out[rid] = short_of(pa, b, j, along, release, "makes room for it", t_s)
            at[rid] = along

    def with_refuges(
        self, out: dict[str, Yield], d: Decision, grants: Holdings
    ) -> dict[str, Yield]:
        """The refuges into the orders: a robot sent aside waits there while it is refused;
        once granted it goes back onto its route where that is clear of the others."""
        self._settle(out, d, grants)
        self.spots = {}  # (robots gone aside hold less)
        # the ways back of those sent back before in this decision: two robots aside do
        # not go back onto one point together (two bound for one goal did, and touched)
        going: dict[str, FloatArray] = {}
        for rid in sorted(self.rejoining, key=lambda r: self._turn(r, d)):
            pa = d.paths.get(rid)
            if pa is None or off_route(pa.agent) < OFF_ROUTE_M:
                self.rejoining.discard(rid)
                self.backed.discard(rid)
                continue
            along, blocker = self.finder.way_back(pa, d, going)
            y = out.get(rid)
            if along is not None and y is not None and y.waits and along_of(pa, y.hold) < along:
                # its order holds it short of the first clear way back (behind one that
                # stands where it would go back): it stays aside; otherwise it goes back
                # where that is clear (not where it left its route), and waits there
                along, blocker = None, y.for_robot
            if along is None:  # no way back clear of the others: it waits aside
                self._stay_aside(out, pa, blocker, d, grants.held)
                continue
            hold = hold_at(pa, along)
            going[rid] = np.linspace((pa.agent.x, pa.agent.y), (hold.x, hold.y), 12)
            out[rid] = Yield(
                rid,
                "",
                hold,
                zone(pa, 0, 0),
                "rejoin",
                d.t_s,
                d.t_s,
                "back onto its route from a refuge",
            )
        return out

    def _settle(self, out: dict[str, Yield], d: Decision, grants: Holdings) -> None:
        """A robot sent aside waits in its refuge while it is refused (and holds nothing of
        its route there); one no longer refused leaves it, back onto its route if off it."""
        for rid in list(self.refuges):
            pa = d.paths.get(rid)
            y = out.get(rid)
            spot = self.refuges[rid]
            agent = d.by_id.get(rid)
            if pa is None or agent is None:
                del self.refuges[rid]
                self.backed.discard(rid)
                continue
            # (a refuge behind it, out of an aisle, is as near as it was when it was found)
            reach = max(self.reach.get(rid, 0.0), self.sizes.params.refuge_m + 1)
            near = math.hypot(agent.x - spot[0], agent.y - spot[1]) <= reach
            if y is not None and y.waits and y.kind != "follow" and near:
                out[rid] = replace(y, refuge=spot, reason=y.reason + "; aside")
                # gone aside, it holds nothing of its route: it asks again to go back
                grants.keep_only(rid, d.occ[rid])
                continue
            del self.refuges[rid]
            self.reach.pop(rid, None)
            if off_route(agent) > OFF_ROUTE_M:
                self.rejoining.add(rid)
            else:
                self.backed.discard(rid)

    def _turn(self, r: str, d: Decision) -> tuple[bool, float, str]:
        """The order in which robots aside go back: one already driving back onto its route
        goes on first: the ways back of the others keep clear of its way (two robots aside
        bound for the same point went back in turn, the first still on its way when the
        second was sent, again and again, and came 0.07 m apart)."""
        a = d.by_id.get(r)
        if a is None:
            return (True, 0.0, r)
        y = d.prev.get(r)
        back = y is not None and y.kind == "rejoin" and a.speed_mps > ON_ITS_WAY_MPS
        return (not back, *a.priority())

    def _stay_aside(
        self, out: dict[str, Yield], pa: RoutePath, blocker: str, d: Decision, held: Held
    ) -> None:
        """`pa`'s robot, aside, has no way back clear of the others (`blocker` the nearest
        in its way): it waits where it is, or goes aside again."""
        rid = pa.agent.id
        b = d.by_id.get(blocker)
        if b is not None and not b.route and blocker not in self.clearing:
            # one without a mission stands in its way back: it makes room
            dest = self.refuge(b, d, held)
            if dest is not None:
                self.clearing[blocker] = (rid, dest)
                out[blocker] = clear_order(b, rid, dest, d.t_s)
        reason = f"{blocker} stands where it would go back onto its route"
        out[rid] = wait_here(pa, blocker, reason, d.t_s, self.sizes.params.static_after_s)
        pb = d.paths.get(blocker)
        # of two aside that stand in each other's way back (bound for one point,
        # each its route through the other), the one that goes first waits where
        # it is and only the other goes aside again (both went, again and again,
        # and came back together, 0.07 m apart)
        aside_too = blocker in self.rejoining or blocker in self.refuges
        first = aside_too and self._turn(rid, d) < self._turn(blocker, d)
        if not first and pb is not None and pb.first_touching(d.occ[rid]) is not None:
            # half way back, it stands in the way of the robot it waits for (its
            # lasers stopped it there, and that robot's lasers stop for it): it goes
            # aside again, so that one can pass
            aside = self.refuge(pa.agent, d, held)
            if aside is not None:
                self.rejoining.discard(rid)
                self.send(pa.agent, aside)
                out[rid] = replace(out[rid], refuge=aside, reason=reason + "; aside")
