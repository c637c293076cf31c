"""The orders the traffic rules give (`Yield`), other than a refusal: short of a stretch not
asked for yet, behind the robot ahead (following), short of a robot in the way, where it
stands, and to a refuge; and when a robot waited for is predicted to be gone."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Container, Mapping
from dataclasses import dataclass

import numpy as np

from sim import cells
from sim.traffic_paths import Decision, IntArray, RoutePath, Sizes, hold_at, least_gap, lookup, zone
from sim.traffic_types import Agent, Hold, Yield

# [m] a robot ahead is one whose disc, or its route this far on, touches the follower's
# route: two routes that merge are seen to before the discs meet
SWEEP_M = 2.0
ON_ITS_WAY_MPS = 0.05  # [m/s] faster than this, a robot is on its way (the traffic rules)


@dataclass(frozen=True, slots=True)
class Follow:
    hold_along: float  # [m] along the follower's route
    order: Yield


def release_of(rid: str, cells_: IntArray, d: Decision, sizes: Sizes, asker: str) -> float:
    """[s] world time robot `rid` is predicted to have left `cells_`: when it has driven
    past the last of its samples that touches them, after its own wait if it waits (and
    not for `asker`)."""
    t_s = d.t_s
    pb = d.paths.get(rid)
    if pb is None:
        return t_s
    j = pb.last_touching(cells_)
    out_m = float(pb.s.along_m[j]) if j is not None else 0.0
    out_m += 2 * sizes.disc_m
    cruise = sizes.params.cruise_mps
    release = t_s + pb.agent.time_to(out_m, cruise)
    mine = d.prev.get(rid)
    if mine is not None and mine.waits and mine.release_s > t_s and mine.for_robot != asker:
        release = max(release, mine.release_s + out_m / cruise)
    return release


def mouth(pa: RoutePath, hold_m: float, j0: int, j1: int, t_s: float) -> Yield:
    """Short of a stretch not asked for yet (samples `j0` to `j1`, held at `hold_m` [m]
    along the route): the robot goes on until it asks."""
    return Yield(
        pa.agent.id,
        "",
        hold_at(pa, hold_m),
        zone(pa, j0, j1),
        "reserve",
        t_s,
        t_s,
        "the stretch ahead is not reserved yet",
    )


def short_of(
    pa: RoutePath, b: Agent, j: int, along: float, release_s: float, why: str, t_s: float
) -> Yield:
    """`pa`'s robot holds at `along` [m], short of `b`, which stands on its route from
    sample `j` on ("<b> <why>")."""
    return Yield(
        pa.agent.id,
        b.id,
        hold_at(pa, along),
        ((float(pa.s.xy[j, 0]), float(pa.s.xy[j, 1])), (b.x, b.y)),
        "head_on",
        t_s,
        release_s,
        f"{b.id} {why}",
    )


def wait_here(pa: RoutePath, other: str, reason: str, t_s: float, static_after_s: float) -> Yield:
    """`pa`'s robot waits where it is for `other` (aside, or to go aside), until
    `static_after_s` [s] from now at least."""
    return Yield(
        pa.agent.id,
        other,
        hold_at(pa, 0.0),
        zone(pa, 0, 0),
        "head_on",
        t_s,
        t_s + static_after_s,
        reason,
    )


def clear_order(b: Agent, rid: str, spot: tuple[float, float], t_s: float) -> Yield:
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


def replace(y: Yield, **changes: object) -> Yield:
    return dataclasses.replace(y, **changes)  # type: ignore[arg-type]


def sweep(pa: RoutePath, disc: IntArray, hold_m: float) -> IntArray:
    """The cells of the robot's disc and, while it drives, of its route's discs
    `SWEEP_M` on (not past `hold_m` along it, where its order holds it)."""
    a = pa.agent
    if a.yielding or a.speed_mps < ON_ITS_WAY_MPS:
        return disc
    near = pa.keys[pa.s.along_m[pa.point] <= min(SWEEP_M, hold_m)]
    out: IntArray = np.union1d(disc, near)
    return out


def leads(pa: RoutePath, pb: RoutePath, sweeps: Mapping[str, IntArray], d: Decision) -> bool:
    """Whether `pa`'s robot goes before `pb`'s though `pb`'s is ahead of it: when `pa`'s
    is just as much ahead of `pb`'s (two routes that merge, the robots side by side), the
    one the last decision let lead keeps the lead, else the one with the smaller margin
    (`Agent.priority`): never each behind the other."""
    a, b = pa.agent, pb.agent
    cb, sb = math.cos(pb.heading), math.sin(pb.heading)
    if (a.x - b.x) * cb + (a.y - b.y) * sb <= 0.0 or pb.first_touching(sweeps[a.id]) is None:
        return False
    before_a, before_b = d.prev.get(a.id), d.prev.get(b.id)
    if before_b is not None and before_b.kind == "follow" and before_b.for_robot == a.id:
        return True
    if before_a is not None and before_a.kind == "follow" and before_a.for_robot == b.id:
        return False
    return a.priority() < b.priority()


def follow(
    pa: RoutePath,
    d: Decision,
    sweeps: Mapping[str, IntArray],
    aside: Container[str],
    sizes: Sizes,
) -> Follow | None:
    """The hold behind the first robot on `pa`'s route ahead (not one it bypasses, nor one
    `aside`): one in front of it whose disc or route `SWEEP_M` on touches `pa`'s route
    (`sweeps`), or a robot without a mission standing on it (not yet an obstacle to
    bypass)."""
    a = pa.agent
    paths, occ, t_s = d.paths, d.occ, d.t_s
    c, s = math.cos(pa.heading), math.sin(pa.heading)
    best: tuple[int, str] | None = None
    for rid in d.touch[a.id]:  # (a sweep that touches no cell of its route: the others)
        if rid in d.static or rid in aside:
            continue  # (a refuge is off the others' routes: it comes back when clear)
        pb = paths.get(rid)
        b = pb.agent if pb is not None else d.by_id[rid]
        if (b.x - a.x) * c + (b.y - a.y) * s <= 0.0:
            continue  # behind it, or beside it
        touching = pa.first_touching(sweeps[rid] if pb is not None else occ[rid])
        if touching is None or (best is not None and touching >= best[0]):
            continue
        if pb is not None and leads(pa, pb, sweeps, d):
            continue  # each is ahead of the other (routes that merge): a goes first
        best = (touching, rid)
    if best is None:
        return None
    j, rid = best
    along = max(float(pa.s.along_m[j]) - sizes.back_m, 0.0)
    if rid not in paths:  # without a mission: it stands in the way for now
        release = t_s + sizes.params.static_after_s
        order = short_of(pa, d.by_id[rid], j, along, release, "stands in its way", t_s)
        return Follow(along, order)
    pb = paths[rid]
    # one going its way (away from it, at a corner too) is followed; one coming at it
    # stands in its way
    same = bool(cells.angle_gap(pb.heading, pa.s_heading(j)) < math.pi / 2)
    idx, hit = lookup(pa.uniq, occ[rid])
    if not same and hit.any():  # where it stands, `pa`'s route passes its way
        i = idx[hit]
        same = bool((least_gap(pa.ang[i], pa.ang_out[i], pb.heading) < math.pi / 2).any())
    release = release_of(rid, occ[rid], d, sizes, a.id)
    order = Yield(
        a.id,
        rid,
        hold_at(pa, along),
        ((float(pa.s.xy[j, 0]), float(pa.s.xy[j, 1])), (pb.agent.x, pb.agent.y)),
        "follow" if same else "head_on",
        t_s,
        release,
        f"behind {rid}" if same else f"{rid} stands in its way",
    )
    return Follow(along, order)
