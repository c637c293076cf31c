"""A robot's route ahead as the traffic rules see it: sampled on a grid fixed to each leg,
as cells, and the plane geometry the rules measure with."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim import cells
from sim.params import NavParams, RobotParams
from sim.traffic_index import FleetIndex
from sim.traffic_types import Agent, Hold, RouteLeg, TrafficParams, Yield

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass
class Samples:
    """A route sampled from the robot's position: points, their leg and place on it."""

    xy: FloatArray  # (n, 2)
    along_m: FloatArray  # (n,) distance along the route from the robot
    leg: npt.NDArray[np.int64]  # (n,) mission leg index
    s_on_leg: FloatArray  # (n,) [m] along that leg
    tangent: FloatArray  # (n, 2) unit direction of travel
    legs_sampled: tuple[RouteLeg, ...]  # the legs the samples lie on, in order
    narrow: BoolArray | None = None  # (n,) no room to bypass a robot there (once looked up)

    def __post_init__(self) -> None:
        self.corners = np.flatnonzero(np.diff(self.leg) != 0) + 1  # where a new leg begins


@dataclass(slots=True)
class RoutePath:
    """A robot's route ahead as cells: each sample's disc, the distinct cells, and the
    directions of travel where the route first enters each and where it last touches it
    (they differ at a corner: a route round a corner passes its cells in both)."""

    agent: Agent
    s: Samples
    keys: IntArray  # (m,) the cells of every sample's disc, sample by sample
    point: IntArray  # (m,) the sample of each
    uniq: IntArray  # (u,) the distinct cells, sorted
    first: IntArray  # (u,) the first sample that touches each
    ang: FloatArray  # (u,) [rad] the direction of travel at that sample
    heading: float  # [rad] the direction of travel now
    inv: IntArray  # (m,) the index in `uniq` of each of `keys`
    ang_out: FloatArray  # (u,) [rad] the direction of travel at the last sample touching each
    last: IntArray  # (u,) the last sample that touches each

    def s_heading(self, j: int) -> float:
        """[rad] the direction of travel at sample `j`."""
        tx, ty = self.s.tangent[j]
        return math.atan2(float(ty), float(tx))

    def cells_in(self, cells_: IntArray) -> BoolArray:
        """(u,) which of the distinct cells `uniq` are among `cells_` (any order)."""
        mask = np.zeros(len(self.uniq), dtype=bool)
        if len(cells_):
            idx, hit = lookup(self.uniq, cells_)
            mask[idx[hit]] = True
        return mask

    def samples_touching(self, cells_: IntArray) -> IntArray:
        """The distinct samples whose disc touches any of `cells_`, in order."""
        if len(cells_) == 0:
            return np.zeros(0, np.int64)
        touched = np.zeros(len(self.s.xy), dtype=bool)
        touched[self.point[self.keys_in(cells_)]] = True
        return np.flatnonzero(touched)

    def last_touching(self, cells_: IntArray) -> int | None:
        """The last sample whose disc touches any of `cells_`, if one does."""
        if len(cells_) == 0:
            return None
        idx, hit = lookup(self.uniq, cells_)
        return int(self.last[idx[hit]].max()) if hit.any() else None

    def first_touching(self, cells_: IntArray) -> int | None:
        """The first sample whose disc touches any of `cells_`, if one does."""
        if len(cells_) == 0:
            return None
        idx, hit = lookup(self.uniq, cells_)
        return int(self.first[idx[hit]].min()) if hit.any() else None

    def keys_in(self, cells_: IntArray) -> BoolArray:
        """(m,) which of `keys` are among `cells_` (`np.isin(keys, cells_)`, from `uniq`)."""
        return self.cells_in(cells_)[self.inv]


def lookup(sorted_keys: IntArray, keys: IntArray) -> tuple[IntArray, BoolArray]:
    """For each of `keys`: its index in `sorted_keys` and whether it is there."""
    if len(sorted_keys) == 0:
        return np.zeros(len(keys), np.int64), np.zeros(len(keys), dtype=bool)
    idx = np.searchsorted(sorted_keys, keys)
    idx = np.minimum(idx, len(sorted_keys) - 1)
    hit: BoolArray = sorted_keys[idx] == keys
    return idx, hit


def segment_distance(p0: FloatArray, p1: FloatArray, points: FloatArray) -> FloatArray:
    """(k,) [m] the distance of each of `points` (k, 2) from the segment p0-p1."""
    d = p1 - p0
    dd = float(d @ d)
    rel = points - p0
    t = np.clip(rel @ d / dd, 0.0, 1.0) if dd > 1e-12 else np.zeros(len(points))
    gap = rel - t[:, None] * d[None, :]
    out: FloatArray = np.sqrt((gap * gap).sum(axis=1))
    return out


def to_segments(x: float, y: float, ends: FloatArray) -> FloatArray:
    """(n,) [m] how far the point (x, y) lies from each segment (x0, y0, x1, y1) of `ends`."""
    p0, d = ends[:, :2], ends[:, 2:] - ends[:, :2]
    rel = np.array([x, y]) - p0
    dd = np.maximum((d * d).sum(axis=1), 1e-12)
    t = np.clip((rel * d).sum(axis=1) / dd, 0.0, 1.0)
    out: FloatArray = np.hypot(*(rel - t[:, None] * d).T)
    return out


def off_route(a: Agent) -> float:
    """[m] how far `a` stands from the line of the leg it is on, or behind the leg's start
    on that line (backed out of an aisle: its way back is off the route the rules see)."""
    leg = a.route[0]
    length = leg.length_m
    if length <= 1e-9:
        return math.hypot(a.x - leg.x0, a.y - leg.y0)
    ux, uy = (leg.x1 - leg.x0) / length, (leg.y1 - leg.y0) / length
    behind = -((a.x - leg.x0) * ux + (a.y - leg.y0) * uy)
    return max(abs((a.x - leg.x0) * uy - (a.y - leg.y0) * ux), behind)


def least_gap(a_in: FloatArray, a_out: FloatArray, b: FloatArray | float) -> FloatArray:
    """The lesser angle between `b` and either direction a route passes a cell in."""
    out: FloatArray = np.minimum(cells.angle_gap(a_in, b), cells.angle_gap(a_out, b))
    return out


def pair_gap(
    a_in: FloatArray, a_out: FloatArray, b_in: FloatArray, b_out: FloatArray
) -> FloatArray:
    """The least angle between the directions two routes pass the same cells in: two
    routes that pass a cell in directions this far apart at least cross there (a route
    round a corner and one leaving that corner go the same way)."""
    return np.minimum(least_gap(a_in, a_out, b_in), least_gap(a_in, a_out, b_out))


@dataclass(frozen=True, slots=True)
class Sizes:
    """The robot's, the navigation's and the rules' parameters, and the lengths the rules
    measure with (`Traffic` finds them)."""

    robot: RobotParams
    nav: NavParams
    params: TrafficParams
    radius_m: float  # [m] the footprint's circle
    disc_m: float  # [m] a robot's disc: that circle and half the protective field
    back_m: float  # [m] a robot without the grant holds its centre this far short of it
    bypass_room_m: float  # [m] room a bypass of a robot standing on the route needs
    gap_rad: float  # [rad] routes this far apart in direction conflict (`crossing_deg`)

    def disc(self, x: float, y: float) -> IntArray:
        """The cells of a robot's disc at (x, y)."""
        keys, _ = cells.disc_cells(np.array([[x, y]]), self.disc_m, self.params.cell_m)
        out: IntArray = np.unique(keys)
        return out


@dataclass(slots=True)
class Decision:
    """What one decision knows of the fleet, found at its start: the robots (in the order
    of the agents), their routes ahead and discs as cells, the broad phase."""

    t_s: float  # [s] world time
    by_id: dict[str, Agent]
    paths: dict[str, RoutePath]  # the robots with a route
    occ: dict[str, IntArray]  # every robot's disc, as cells
    static: set[str]  # the robots to bypass (`Traffic._static`)
    # per robot, the robots that may share a cell with it (`Traffic._neighbours`)
    near: dict[str, dict[str, None]]
    # and those of its neighbours whose disc or route `SWEEP_M` on touch its route
    # (`Traffic._touching`): the only ones that can stand or come in its way
    touch: dict[str, list[str]]
    prev: Mapping[str, Yield]  # the last decision's orders
    cull: bool  # the broad phase and the fleet index (`Traffic`)
    _index: FleetIndex | None = None

    def index(self) -> FleetIndex:
        """The decision's fleet indexed (`sim.traffic_index`), built the first time a rule
        asks for it."""
        if self._index is None:
            paths = self.paths
            self._index = FleetIndex.build(
                self.by_id,
                ((a.x, a.y) for a in self.by_id.values()),
                {
                    rid: (paths[rid].uniq, k) if rid in paths else (k,)
                    for rid, k in self.occ.items()
                },
                {
                    rid: [(leg.x0, leg.y0, leg.x1, leg.y1) for leg in pa.agent.route]
                    for rid, pa in paths.items()
                },
            )
        return self._index


def hold_at(pa: RoutePath, along_m: float) -> Hold:
    """The hold point `along_m` [m] along `pa`'s route."""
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


def zone(pa: RoutePath, j0: int, j1: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """[m] the world points of `pa`'s samples `j0` and `j1`."""
    xy = pa.s.xy
    return (float(xy[j0, 0]), float(xy[j0, 1])), (float(xy[j1, 0]), float(xy[j1, 1]))


def along_of(pa: RoutePath, hold: Hold) -> float:
    """[m] along `pa`'s route: where `hold` is (0 behind it, inf beyond what it sees)."""
    if len(pa.s.leg) == 0:
        return math.inf
    on = np.flatnonzero(pa.s.leg == hold.leg)
    if len(on) == 0:
        return 0.0 if hold.leg < int(pa.s.leg[0]) else math.inf
    k = int(on[np.argmin(np.abs(pa.s.s_on_leg[on] - hold.s_m))])
    return float(pa.s.along_m[k])


def ahead(pa: RoutePath, pb: RoutePath) -> bool:
    """Whether `pb`'s robot is in front of `pa`'s (in its direction of travel)."""
    a, b = pa.agent, pb.agent
    return (b.x - a.x) * math.cos(pa.heading) + (b.y - a.y) * math.sin(pa.heading) > 0.0


def in_front(pa: RoutePath, pb: RoutePath, occ_b: IntArray, j1: int) -> bool:
    """Whether `pb`'s robot stands on `pa`'s route, in front of `pa`'s robot, up to
    sample `j1`, going the same way."""
    j = pa.first_touching(occ_b)
    return (
        j is not None
        and j <= j1
        and bool(cells.angle_gap(pb.heading, pa.s_heading(j)) < math.pi / 2)
        and ahead(pa, pb)
    )
