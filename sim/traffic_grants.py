"""The grants: the cells each robot holds, asked for a stretch at a time and granted whole or
not at all, kept until driven past, taken back before entry for a robot that would be late."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sim import cells
from sim.traffic_narrow import Narrows
from sim.traffic_orders import release_of
from sim.traffic_paths import (
    BoolArray,
    Decision,
    FloatArray,
    IntArray,
    RoutePath,
    Sizes,
    hold_at,
    in_front,
    least_gap,
    lookup,
    pair_gap,
    zone,
)
from sim.traffic_types import Yield

STOP_SPARE_M = 0.05  # [m] a robot this close to its hold point and creeping onto it can stop there
# [m] two discs farther apart than this on the samples of a request do not conflict, cells
# shared or not: half a sample's step for the distance the samples miss between them
CLOSE_SPARE_M = 0.125


@dataclass(slots=True)
class Request:
    rid: str
    j0: int  # the first restricted sample it does not hold
    j1: int  # the place it may stand at, beyond them
    hold_m: float  # [m] along its route: where it waits without the grant
    urgent: bool  # it can no longer stop short of them
    cells: IntArray  # the cells it asks for (those it does not hold yet)
    ang: FloatArray  # their directions of travel (where its route enters each)
    ang_out: FloatArray  # and where it last touches each (`RoutePath.ang_out`)


Saved = tuple[dict[str, tuple[IntArray, FloatArray]], IntArray | None]


class Grants:
    """The cells each robot holds: the one owner of `held` (and of `took`, the cells granted
    by taking a grant back, which are not taken back in turn)."""

    def __init__(self, sizes: Sizes, narrows: Narrows) -> None:
        self.sizes = sizes
        self.narrows = narrows
        self.held: dict[str, tuple[IntArray, FloatArray]] = {}  # sorted cells, directions
        self.took: dict[str, IntArray] = {}  # cells granted by taking a grant back: kept

    def prune(self, paths: Mapping[str, RoutePath]) -> None:
        """Keep of each robot's cells those still ahead of it, in the same direction."""
        for rid in list(self.held):
            pa = paths.get(rid)
            if pa is None:
                del self.held[rid]
                continue
            keys, ang = self.held[rid]
            idx, hit = lookup(pa.uniq, keys)
            keep = hit.copy()
            gap = least_gap(pa.ang[idx[hit]], pa.ang_out[idx[hit]], ang[hit])
            keep[hit] = gap < self.sizes.gap_rad
            self.held[rid] = (keys[keep], ang[keep])
        for rid in list(self.took):
            if rid not in self.held or not np.isin(self.took[rid], self.held[rid][0]).any():
                del self.took[rid]

    def holds(self, rid: str) -> bool:
        """Whether robot `rid` holds any cell."""
        return len(self.held.get(rid, ((),))[0]) > 0

    def counts(self) -> dict[str, int]:
        """By robot: how many cells it holds (those that hold any)."""
        return {rid: len(k) for rid, (k, _) in self.held.items() if len(k)}

    def keep_only(self, rid: str, cells_: IntArray) -> None:
        """Robot `rid` keeps of what it holds only `cells_` (gone aside: those under it)."""
        if rid in self.held:
            keys, ang = self.held[rid]
            keep = np.isin(keys, cells_)
            self.held[rid] = (keys[keep], ang[keep])

    def saved(self, robots: list[str], rid: str) -> Saved:
        """What `take_back` for `rid` from `robots` may change, to `restore` it."""
        return {b: self.held[b] for b in robots if b in self.held}, self.took.get(rid)

    def restore(self, saved: Saved, rid: str) -> None:
        kept, took = saved
        self.held.update(kept)
        if took is None:
            self.took.pop(rid, None)
        else:
            self.took[rid] = took

    def request(self, pa: RoutePath, restricted: BoolArray, d: Decision) -> Request | None:
        """The stretch `pa`'s robot must hold before it goes on: from its first restricted
        sample it does not hold to the next sample where it may stand (restricted for
        nobody, no robot on it), or to the end of what it sees of its route."""
        occ = d.occ
        held_keys = self.held.get(pa.agent.id, (np.zeros(0, np.int64),))[0]
        # the cells under it are its own already: the others see it standing there
        missing = ~pa.keys_in(held_keys) & ~pa.keys_in(occ[pa.agent.id])
        not_held = np.zeros(len(pa.s.xy), dtype=bool)
        not_held[pa.point[missing]] = True
        todo = np.flatnonzero(restricted & not_held)
        if len(todo) == 0:
            return None
        j0 = int(todo[0])
        near = d.near[pa.agent.id]
        others = [occ[rid] for rid in d.touch[pa.agent.id]]
        taken = np.zeros(len(pa.s.xy), dtype=bool)
        if others:
            taken[pa.samples_touching(np.concatenate(others))] = True
        free = np.flatnonzero(~restricted[j0:] & ~taken[j0:])
        j1 = j0 + int(free[0]) if len(free) else len(pa.s.xy) - 1
        mine = pa.point <= j1
        want = np.unique(pa.keys[mine & missing])
        idx, _ = lookup(pa.uniq, want)
        along0 = float(pa.s.along_m[j0])
        hold_m = max(along0 - self.sizes.back_m, 0.0)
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
        urgent = j0 > 0 and hold_m + STOP_SPARE_M < v * v / (2 * self.sizes.nav.brake_mps2)
        return Request(pa.agent.id, j0, j1, hold_m, urgent, want, pa.ang[idx], pa.ang_out[idx])

    def due(self, pa: RoutePath, req: Request) -> bool:
        """Whether the robot asks for the stretch now: it would reach it within
        `request_s`, or it is about to need to brake for it."""
        p = self.sizes.params
        v = pa.agent.speed_mps
        if req.urgent or req.j0 == 0:
            return True
        if req.hold_m <= v * v / (2 * self.sizes.nav.brake_mps2) + 2 * p.step_m + 1.0:
            return True
        return pa.agent.time_to(float(pa.s.along_m[req.j0]), p.cruise_mps) <= p.request_s

    def conflict(
        self,
        req: Request,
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
        against = gap >= self.sizes.gap_rad
        if not against.any():
            return False
        if paths is None or other not in paths:
            return True
        return self._close(req, paths[req.rid], paths[other], req.cells[hit][against], own)

    def _close(
        self,
        req: Request,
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
        reach = 2 * self.sizes.disc_m + CLOSE_SPARE_M
        return bool(d2.min() < reach * reach)

    def blockers(self, req: Request, d: Decision) -> list[str]:
        """The robots that hold, or stand on, a cell of `req` in another direction, and
        those ahead of its robot on its way that will need a cell of `req` in another
        direction: they go first (it cannot get there before them)."""
        paths, occ = d.paths, d.occ
        out: list[str] = []
        near = d.near[req.rid]
        for rid, (keys, ang) in self.held.items():
            if rid in near and self.conflict(req, keys, ang, paths, rid, occ.get(rid)):
                out.append(rid)
        pa = paths[req.rid]
        for rid in d.touch[req.rid]:  # (neither on its stretch nor in front: the others)
            pb = paths.get(rid)
            if pb is None or rid in out:
                continue
            _, hit = lookup(occ[rid], req.cells)
            gap = least_gap(req.ang[hit], req.ang_out[hit], pb.heading)
            against = gap >= self.sizes.gap_rad
            if (
                hit.any()
                and rid not in d.static
                and against.any()
                and self._close(req, pa, pb, req.cells[hit][against], route=False)
            ):
                out.append(rid)  # it stands on the stretch, going another way
            elif in_front(pa, pb, occ[rid], req.j1) and self.conflict(
                req, pb.uniq, pb.ang, paths, rid
            ):
                # one ahead going its way, that turns off across the stretch: a platoon
                # splits in its order, whoever has the smaller margin (standing still for
                # a while does not change that: it stands in the way all the same)
                out.append(rid)
        return out

    def take_back(self, req: Request, blockers: list[str], d: Decision) -> bool:
        """Re-order before entry: the grants of `blockers` are taken back for `req` when
        its robot has the smaller margin (by `reorder_s`), would be late waiting for them,
        and every one of them only holds the stretch (stands on none of it) and can still
        stop short of it. A grant got this way is not taken back in turn."""
        paths, occ = d.paths, d.occ
        # a robot behind it on its way cannot pass it: what it holds across the way of
        # the one in front goes back whatever the margins
        heading = paths[req.rid].heading
        behind = all(
            b in paths
            and cells.angle_gap(paths[b].heading, heading) < math.pi / 2
            and paths[b].first_touching(occ[req.rid]) is not None
            for b in blockers
        )
        if d.by_id[req.rid].margin_s is None and not behind:
            return False
        cut = self._cuttable(req, blockers, d, behind)
        if cut is None or not self._goes_first(req, blockers, d, behind, cut[1]):
            return False
        before = {b: self.held[b] for b in cut[0]}
        for b in cut[0]:
            if behind:
                self._cut_behind(b, req, paths)
            else:
                self._cut_beyond_stop(b, paths[b])
        if self.blockers(req, d):
            self.held.update(before)  # it would still be refused: nothing is taken back
            return False
        self.took[req.rid] = req.cells
        return True

    def _cuttable(
        self, req: Request, blockers: list[str], d: Decision, behind: bool
    ) -> tuple[list[str], float] | None:
        """The blockers whose grants may go back for `req`, and [s] how long its robot
        would be late waiting for them; None when one of them keeps its grant."""
        paths, occ = d.paths, d.occ
        a = d.by_id[req.rid]
        p = self.sizes.params
        cut: list[str] = []
        wait = 0.0
        for b in blockers:
            pb = paths.get(b)
            if pb is None or b in self.took or b not in self.held:  # (`took`: pruned)
                return None
            if not pb.agent.steerable:
                return None  # its base is released: it keeps what it holds
            if np.isin(occ[b], req.cells).any():
                return None  # it stands on the stretch
            if in_front(paths[req.rid], pb, occ[b], req.j1):
                return None  # it stands in the way there: it gets there first
            touching = pb.samples_touching(req.cells)
            if len(touching) == 0:
                return None
            # it must stop short of them, and short of an aisle on its way to them: inside
            # one, it would close it (one inside has entered: its grant stays). Behind the
            # robot that asks, it keeps the aisle: it cannot pass that robot, and the way
            # on is the first robot's (`_cut_behind`)
            j = int(touching[0])
            aisle = np.flatnonzero(self.narrows.of(pb.s, d.cull)[: j + 1])
            if len(aisle) and not behind:
                j = int(aisle[0])
            room = float(pb.s.along_m[j]) - self.sizes.back_m
            v = pb.agent.speed_mps
            if room < v * v / (2 * self.sizes.nav.brake_mps2) + 2 * p.step_m + 0.5:
                return None  # it has entered, or can no longer stop short of it
            cut.append(b)
            release = release_of(b, req.cells, d, self.sizes, req.rid)
            wait = max(wait, release - d.t_s - a.time_to(req.hold_m, p.cruise_mps))
        return cut, wait

    def _goes_first(
        self, req: Request, blockers: list[str], d: Decision, behind: bool, wait: float
    ) -> bool:
        """Whether `req`'s robot goes before `blockers` by the margins, `wait` [s] being how
        late it would be waiting for them (always, from behind them)."""
        # the margins compared are those without this wait (a waiting robot's margin
        # counts its wait already: the wait itself must not turn the order round)
        mine = d.prev.get(req.rid)
        counted = mine is not None and mine.waits and mine.for_robot in blockers
        own = (d.by_id[req.rid].margin_s or 0.0) + (wait if counted else 0.0)
        if not behind and own - wait >= 0.0:
            return False  # it would not be late: first come, first served
        for b in blockers:
            m = d.by_id[b].margin_s
            if not behind and m is not None and m < own + self.sizes.params.reorder_s:
                return False
        return True

    def _cut_beyond_stop(self, b: str, pb: RoutePath) -> None:
        """Robot `b` gives back all it holds beyond where it can still stop, not the
        contested cells alone: what it keeps must not hold up the one it gave way to."""
        v = pb.agent.speed_mps
        reach = v * v / (2 * self.sizes.nav.brake_mps2) + self.sizes.back_m
        committed = np.unique(pb.keys[pb.s.along_m[pb.point] <= reach])
        keys, ang = self.held[b]
        keep = np.isin(keys, committed)
        self.held[b] = (keys[keep], ang[keep])

    def _cut_behind(self, b: str, req: Request, paths: Mapping[str, RoutePath]) -> None:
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

    def _opposite(self, req: Request, rid: str, paths: Mapping[str, RoutePath]) -> bool:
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

    def grant(self, req: Request) -> None:
        keys, ang = self.held.get(req.rid, (np.zeros(0, np.int64), np.zeros(0)))
        k = np.concatenate((keys, req.cells))
        a = np.concatenate((ang, req.ang))
        order = np.argsort(k, kind="stable")
        k, a = k[order], a[order]
        keep = np.concatenate(([True], np.diff(k) != 0)) if len(k) else np.zeros(0, bool)
        self.held[req.rid] = (k[keep], a[keep])

    def refused(self, req: Request, blockers: list[str], d: Decision) -> Yield:
        """The order of `req`'s robot, refused for `blockers`: it holds short of the
        stretch until the last of them is predicted to have left it."""
        pa = d.paths[req.rid]
        releases = {b: release_of(b, req.cells, d, self.sizes, req.rid) for b in blockers}
        first = max(blockers, key=lambda b: (releases[b], b))
        head_on = any(self._opposite(req, b, d.paths) for b in blockers)
        narrow = bool(self.narrows.of(pa.s, d.cull)[req.j0 : req.j1 + 1].any())
        what = "the aisle" if narrow else "the crossing" if not head_on else "the stretch"
        return Yield(
            req.rid,
            first,
            hold_at(pa, req.hold_m),
            zone(pa, req.j0, req.j1),
            "head_on" if head_on else "crossing",
            d.t_s,
            releases[first],
            f"{what} ahead is held by {', '.join(sorted(blockers))}",
        )

    def reserved(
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
