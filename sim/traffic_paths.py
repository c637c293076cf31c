"""A robot's route ahead as the traffic rules see it: sampled on a grid fixed to each leg,
as cells, and the plane geometry the rules measure with."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim import cells
from sim.traffic_types import Agent, RouteLeg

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
    """[m] how far `a` stands from the line of the leg it is on."""
    leg = a.route[0]
    length = leg.length_m
    if length <= 1e-9:
        return math.hypot(a.x - leg.x0, a.y - leg.y0)
    ux, uy = (leg.x1 - leg.x0) / length, (leg.y1 - leg.y0) / length
    return abs((a.x - leg.x0) * uy - (a.y - leg.y0) * ux)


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
