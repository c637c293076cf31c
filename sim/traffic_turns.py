"""One decision's requests granted in turn: the urgent first, then those inside, those that
have waited `starve_s`, then by margin; no overtaking of a robot queued before."""

from __future__ import annotations

from collections.abc import Mapping

from sim.traffic_grants import Grants, Request
from sim.traffic_orders import mouth
from sim.traffic_paths import BoolArray, Decision
from sim.traffic_types import Yield


class Turns:
    """The requests of one decision and what they got: the orders of those refused or not
    asking yet (`out`, and where each holds its robot, `at` [m] along its route), and for
    whom each was refused (`refused`)."""

    def __init__(self, grants: Grants, d: Decision, restricted: Mapping[str, BoolArray]) -> None:
        self.grants = grants
        self.d = d
        self.restricted = restricted
        self.out: dict[str, Yield] = {}
        self.at: dict[str, float] = {}  # [m] along its route: where each order holds the robot
        self.refused: dict[str, list[str]] = {}
        self.revoked: dict[str, str] = {}  # holders whose grant was taken back, and for whom
        self.queued: list[Request] = []  # the requests refused so far, in order
        self.mouths: dict[str, Request] = {}  # the next stretch each robot is to ask for

    def decide(self) -> None:
        """Every robot's next stretch asked for if due, and granted or refused in turn;
        the authority of one not asking yet ends short of it."""
        d = self.d
        requests: list[Request] = []
        for rid, pa in d.paths.items():
            req = self.grants.request(pa, self.restricted[rid], d)
            if req is None:
                continue
            self.mouths[rid] = req
            if self.grants.due(pa, req):
                requests.append(req)
        # who asks first: those that can no longer stop, those inside, those that have
        # waited `starve_s` already (no robot waits for ever behind a stream of robots
        # with smaller margins), then by margin
        requests.sort(key=lambda q: (not q.urgent, q.j0 > 0, *self.turn(q.rid)))
        for req in requests:
            self._ask(req)
        for rid in self.revoked:
            again = self.grants.request(d.paths[rid], self.restricted[rid], d)
            if again is not None and rid not in self.out:
                blockers = self.grants.blockers(again, d) or [self.revoked[rid]]
                self._refuse(again, blockers)
                self.mouths.pop(rid, None)
        for rid, req in self.mouths.items():
            # not asked for yet: the authority ends short of it (a robot alone on the map
            # needs none: nobody can take the stretch before it asks)
            if rid not in self.out and len(d.by_id) > 1:
                self.out[rid] = mouth(d.paths[rid], req.hold_m, req.j0, req.j1, d.t_s)
                self.at[rid] = req.hold_m

    def starving(self, rid: str) -> bool:
        """Whether robot `rid` has waited `starve_s` already."""
        a = self.d.by_id[rid]
        starve = self.grants.sizes.params.starve_s
        return bool(
            a.yielding and a.still_since_s is not None and self.d.t_s - a.still_since_s >= starve
        )

    def turn(self, rid: str) -> tuple[bool, float, float, str]:
        """The order of requests after urgency: among those that starve, the one that has
        waited longest, then by margin."""
        a = self.d.by_id[rid]
        since = a.still_since_s if self.starving(rid) and a.still_since_s is not None else 0.0
        return (not self.starving(rid), since, *a.priority())

    def waits_on(self, rid: str, other: str) -> bool:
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
            todo.extend(self.refused.get(x, ()))
            y = self.d.prev.get(x)
            if y is not None and y.waits and y.for_robot:
                todo.append(y.for_robot)
        return False

    def queued_before(self, req: Request) -> list[str]:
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
        holds = self.grants.holds(req.rid)
        return [
            q.rid
            for q in self.queued
            if not self.waits_on(q.rid, req.rid)
            and self.turn(q.rid) < self.turn(req.rid)
            and (not holds or self.starving(q.rid))
            and self.grants.conflict(req, q.cells, q.ang, self.d.paths, q.rid)
        ]

    def _ask(self, req: Request) -> None:
        """`req` granted, or refused for the robots in its way or queued before it."""
        d, grants = self.d, self.grants
        blockers = grants.blockers(req, d)
        if blockers:
            saved = grants.saved(blockers, req.rid)
            if grants.take_back(req, blockers, d):
                if self.queued_before(req):
                    # it would wait all the same, for robots queued before it: nothing
                    # is taken back (taken back for a robot the queue then refused,
                    # a grant went back and forth between two decisions, and the
                    # holder between its refuge and its route, for good)
                    grants.restore(saved, req.rid)
                else:
                    self.revoked.update((b, req.rid) for b in blockers)
                    blockers = grants.blockers(req, d)
        if not blockers:
            blockers = self.queued_before(req)
        if blockers:
            self.queued.append(req)
            self._refuse(req, blockers)
            return
        grants.grant(req)
        # its authority ends short of the next stretch it does not hold: if the
        # decisions stop coming, it stops there
        nxt = grants.request(d.paths[req.rid], self.restricted[req.rid], d)
        if nxt is None:
            del self.mouths[req.rid]
        else:
            self.mouths[req.rid] = nxt

    def _refuse(self, req: Request, blockers: list[str]) -> None:
        self.refused[req.rid] = blockers
        self.out[req.rid] = self.grants.refused(req, blockers, self.d)
        self.at[req.rid] = req.hold_m
