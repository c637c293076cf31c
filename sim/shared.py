"""One shared world: every robot's footprint in every other robot's laser scene, and the
traffic rules fed from the robots themselves. The offline fleet run and the service use it.

A robot appears to the others as an `Obstacle` whose id is `robot:<id>` and whose
rectangle is its chassis at its true pose (the lasers add their own noise). The footprints
are refreshed at the laser rate, so what a robot sees of another is at most one laser
period (0.1 s) old, plus whatever the transport adds (stated where it is used).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sim.causes import Cause
from sim.geometry import RectSet
from sim.params import RobotParams
from sim.planning import MissionPlan
from sim.scene import Footprint
from sim.spatial import FootprintGrid
from sim.traffic import Agent, RouteLeg
from sim.types import Obstacle, Rect

STILL_MPS = 0.02  # [m/s] slower than this, a robot stands still


def robot_obstacle_id(robot_id: str) -> str:
    """The id of a robot's footprint in the others' scenes: its cause, `robot:<id>`."""
    return str(Cause.of_robot(robot_id))


def robot_of(obstacle_id: str) -> str | None:
    """The robot an obstacle id stands for, or None for anything else."""
    cause = Cause.parse(obstacle_id)
    return None if cause is None else cause.robot_id


@dataclass(frozen=True, slots=True)
class RobotState:
    """What the shared world keeps of one robot: its true pose, and what traffic needs."""

    id: str
    x: float  # [m] true
    y: float  # [m]
    theta: float  # [rad]
    speed_mps: float
    t_s: float  # [s] world time of this state
    margin_s: float | None = None
    route: tuple[RouteLeg, ...] = ()
    s_m: float = 0.0  # [m] along the first leg of `route`
    yielding: bool = False
    waiting_for: str | None = None  # the robot its lasers stopped it for
    eta: tuple[tuple[float, float], ...] = ()  # (along [m], in [s]): see `traffic.Agent`
    steerable: bool = True  # its way may be changed: see `traffic.Agent`

    def footprint(self, robot: RobotParams) -> Rect:
        return Rect(self.x, self.y, robot.length_m, robot.width_m, self.theta, "robot", self.id)


# [m] farther than this behind its leg's start, a robot has a way back to it to drive (the
# route the traffic rules see begins where it stands)
BEHIND_M = 0.5


def route_left(
    plan: MissionPlan, leg_i: int, x: float, y: float
) -> tuple[tuple[RouteLeg, ...], float]:
    """The legs a robot still has to drive from leg `leg_i` (0-based) and how far along it
    the point (x, y) lies [m] (its projection on the leg's line, no farther than its end;
    negative behind its start: a robot backed out of an aisle has that way back to drive)."""
    legs = plan.legs[leg_i:]
    route = tuple(RouteLeg(lp.index, lp.start.x, lp.start.y, lp.end.x, lp.end.y) for lp in legs)
    if not route:
        return (), 0.0
    first = plan.legs[leg_i]
    ux, uy = math.cos(first.heading_rad), math.sin(first.heading_rad)
    s = (x - first.start.x) * ux + (y - first.start.y) * uy
    if s > -BEHIND_M:
        s = max(s, 0.0)  # (at its start, within what a start may be off by)
    return route, min(s, first.distance_m)


def eta_of(ts: list[float], vs: list[float], tau: float) -> tuple[tuple[float, float], ...]:
    """(along [m], in [s] from `tau`) breakpoints of a piecewise-linear speed v(t)."""
    out = [(0.0, 0.0)]
    along = 0.0
    for k in range(1, len(ts)):
        along += 0.5 * (vs[k] + vs[k - 1]) * (ts[k] - ts[k - 1])
        out.append((along, ts[k] - tau))
    return tuple(out)


class SharedWorld:
    """Robots' latest true states, the footprints the others see, and how long each has
    been standing still (the traffic rules stop waiting for one that stands too long).

    Who is within the view radius of whom is looked up in a grid of cells as large as the
    radius (`sim.spatial.FootprintGrid`), moved in place as each state arrives."""

    def __init__(self, robot: RobotParams, view_radius_m: float) -> None:
        self.robot = robot
        self.view_radius_m = view_radius_m  # [m] a footprint farther than this is not shown
        self.states: dict[str, RobotState] = {}
        self._still_since: dict[str, float] = {}
        self._obstacles: dict[str, Obstacle] = {}
        self._grid = FootprintGrid(view_radius_m)

    def update(self, state: RobotState) -> None:
        self.states[state.id] = state
        if state.speed_mps < STILL_MPS:
            self._still_since.setdefault(state.id, state.t_s)
        else:
            self._still_since.pop(state.id, None)
        self._obstacles[state.id] = Footprint(
            robot_obstacle_id(state.id), state.footprint(self.robot), 0.0
        )
        self._grid.put(state.id, state.x, state.y)

    def remove(self, robot_id: str) -> None:
        self.states.pop(robot_id, None)
        self._still_since.pop(robot_id, None)
        self._obstacles.pop(robot_id, None)
        self._grid.remove(robot_id)

    def footprints(self) -> dict[str, Rect]:
        """Every robot's footprint, by id (as the others see it)."""
        return {rid: o.rect for rid, o in self._obstacles.items()}

    def still_since(self, robot_id: str) -> float | None:
        return self._still_since.get(robot_id)

    def view(self, robot_id: str) -> list[Obstacle]:
        """The other robots' footprints within the view radius of `robot_id` (their centres,
        the boundary included), in the order the robots first came (`view_by_scan`'s)."""
        me = self.states.get(robot_id)
        if me is None:
            return []
        near = self._grid.within(me.x, me.y, self.view_radius_m, skip=robot_id)
        obstacles = self._obstacles
        return [obstacles[rid] for rid in near]

    def view_by_scan(self, robot_id: str) -> list[Obstacle]:
        """`view` by a scan of every robot: the reference the grid is tested against."""
        me = self.states.get(robot_id)
        if me is None:
            return []
        r2 = self.view_radius_m**2
        return [
            o
            for rid, o in self._obstacles.items()
            if rid != robot_id and (o.rect.cx - me.x) ** 2 + (o.rect.cy - me.y) ** 2 <= r2
        ]

    def agents(self) -> list[Agent]:
        """Every robot as the traffic rules see it."""
        return [
            Agent(
                s.id,
                s.x,
                s.y,
                s.route,
                s.s_m,
                s.margin_s,
                s.speed_mps,
                self._still_since.get(s.id),
                s.yielding,
                s.waiting_for,
                s.eta,
                s.steerable,
            )
            for s in self.states.values()
        ]


# --------------------------------------------------------------------------- clearance


def rect_distance(a: Rect, b: Rect) -> float:
    """[m] the least distance between two rectangles; 0 when they touch or overlap."""
    pa, pb = a.corners(), b.corners()
    if _overlap(pa, pb):
        return 0.0
    best = math.inf
    for pts, poly in ((pa, pb), (pb, pa)):
        for px, py in pts:
            for i in range(4):
                (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % 4]
                best = min(best, point_segment_distance(px, py, x0, y0, x1, y1))
    return best


def point_segment_distance(
    px: float, py: float, x0: float, y0: float, x1: float, y1: float
) -> float:
    """[m] from (px, py) to the segment (x0, y0)-(x1, y1)."""
    dx, dy = x1 - x0, y1 - y0
    dd = dx * dx + dy * dy
    t = 0.0 if dd <= 0 else min(max(((px - x0) * dx + (py - y0) * dy) / dd, 0.0), 1.0)
    return math.hypot(px - (x0 + t * dx), py - (y0 + t * dy))


def _overlap(pa: Sequence[tuple[float, float]], pb: Sequence[tuple[float, float]]) -> bool:
    """Separating axes of two convex quadrilaterals."""
    for poly in (pa, pb):
        for i in range(4):
            (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % 4]
            nx, ny = y0 - y1, x1 - x0
            a = [nx * x + ny * y for x, y in pa]
            b = [nx * x + ny * y for x, y in pb]
            if max(a) < min(b) or max(b) < min(a):
                return False
    return True


def least_between_robots(footprints: Mapping[str, Rect], below_m: float) -> float:
    """The least distance [m] between any two footprints where it is below `below_m`
    (else `below_m`): the protective field the traffic rules keep."""
    return closest_robots(footprints, below_m)[0]


SWEEP_BELOW = 64  # robots: fewer than this, the pairs are swept in Python
GAP_TOL_M = 1e-9  # [m] a pair no nearer than the best by this is not measured exactly


def closest_robots(
    footprints: Mapping[str, Rect], below_m: float
) -> tuple[float, tuple[str, str] | None]:
    """`least_between_robots`, and the two robots (by id, sorted) at that distance (None
    when no two are closer than `below_m`).

    The candidates are the pairs in the same or neighbouring cells of a grid as wide as
    `below_m` plus the widest chassis (every pair closer than `below_m` is one), found and
    bounded below by the gap of their axis-aligned boxes at once in numpy; the exact
    distance is computed for the nearest boxes only, in order, until a box is as far as
    the best so far (a chassis lies within its box): the least gap to within GAP_TOL_M (the
    boxes' and the chassis' arithmetic round apart in the last bits). A thousand robots in
    lanes: one pass of numpy rather than half a million pairs in Python."""
    n = len(footprints)
    if n < SWEEP_BELOW or not math.isfinite(below_m):
        return closest_by_sweep(footprints, below_m)
    ids = list(footprints)
    rects = [footprints[i] for i in ids]
    cx = np.fromiter((r.cx for r in rects), float, n)
    cy = np.fromiter((r.cy for r in rects), float, n)
    if not (np.isfinite(cx).all() and np.isfinite(cy).all()):
        return closest_by_sweep(footprints, below_m)
    half_l = np.fromiter((r.length_m / 2 for r in rects), float, n)
    half_w = np.fromiter((r.width_m / 2 for r in rects), float, n)
    cos = np.abs(np.cos(np.fromiter((r.yaw for r in rects), float, n)))
    sin = np.sqrt(np.maximum(0.0, 1.0 - cos * cos))
    hx, hy = half_l * cos + half_w * sin, half_l * sin + half_w * cos  # box half-extents
    reach = below_m + 2.0 * float(max(hx.max(), hy.max()))
    a, b = _neighbour_pairs(cx, cy, reach)
    gap = np.hypot(
        np.maximum(0.0, np.abs(cx[a] - cx[b]) - hx[a] - hx[b]),
        np.maximum(0.0, np.abs(cy[a] - cy[b]) - hy[a] - hy[b]),
    )
    near = np.flatnonzero(gap < below_m)
    best, pair = below_m, None
    for k in near[np.argsort(gap[near], kind="stable")]:
        if gap[k] >= best - GAP_TOL_M:
            break  # this box, and every later one, is as far as the best or farther
        ia, ib = ids[a[k]], ids[b[k]]
        d = rect_distance(footprints[ia], footprints[ib])
        if d < best:
            best, pair = d, (min(ia, ib), max(ia, ib))
    return best, pair


def _neighbour_pairs(
    cx: np.ndarray, cy: np.ndarray, cell_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (i < j by cell, then by index) of points in the same or neighbouring
    square cells `cell_m` wide: indices into `cx`, `cy`."""
    n = len(cx)
    ix = np.floor((cx - cx.min()) / cell_m).astype(np.int64)
    iy = np.floor((cy - cy.min()) / cell_m).astype(np.int64)
    width = int(iy.max()) + 3
    key = ix * width + iy
    order = np.argsort(key, kind="stable")
    ks = key[order]
    out_a, out_b = [], []
    # each pair of neighbouring cells once: the cell itself, and four of its eight
    for dx, dy in ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1)):
        lo = np.searchsorted(ks, key + dx * width + dy, "left")
        hi = np.searchsorted(ks, key + dx * width + dy, "right")
        counts = hi - lo
        total = int(counts.sum())
        if total == 0:
            continue
        first = np.repeat(lo, counts)
        offset = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
        ia, ib = np.repeat(np.arange(n), counts), order[first + offset]
        if (dx, dy) == (0, 0):
            keep = ia < ib
            ia, ib = ia[keep], ib[keep]
        out_a.append(ia)
        out_b.append(ib)
    if not out_a:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    return np.concatenate(out_a), np.concatenate(out_b)


def closest_by_sweep(
    footprints: Mapping[str, Rect], below_m: float
) -> tuple[float, tuple[str, str] | None]:
    """`closest_robots` by a sweep along x in Python (few robots, and the reference)."""
    best = below_m
    pair: tuple[str, str] | None = None
    items = sorted(footprints.items(), key=lambda kv: kv[1].cx)
    for i, (ida, ra) in enumerate(items):
        rad_a = math.hypot(ra.length_m, ra.width_m) / 2
        for idb, rb in items[i + 1 :]:
            rad_b = math.hypot(rb.length_m, rb.width_m) / 2
            if rb.cx - ra.cx - rad_a - rad_b > best:
                break  # sorted by x: every later one is farther still
            if math.hypot(ra.cx - rb.cx, ra.cy - rb.cy) - rad_a - rad_b > best:
                continue
            d = rect_distance(ra, rb)
            if d < best:
                best, pair = d, (min(ida, idb), max(ida, idb))
    return best, pair


def least_clearance(
    footprints: Mapping[str, Rect],
    fixtures: RectSet,
    obstacles: Iterable[Rect],
    below_m: float,
    met_by: Sequence[str | None] | None = None,
) -> tuple[float, list[tuple[str, str]]]:
    """The least distance [m] between any two footprints, and between a footprint and a
    fixture or an obstacle, where it is below `below_m` (else `below_m`); and the pairs
    that touch: (robot id, what it touches). Exact: a pair is skipped only when the
    distance of the centres, less both half diagonals, already exceeds the least found.

    `met_by`, one per obstacle: the only robot that meets it (a mission's scripted
    obstacle, which no other robot sees: it is not there for them), or None: every robot."""
    best = below_m
    touching: list[tuple[str, str]] = []
    items = sorted(footprints.items())
    fixed = list(obstacles)
    only = list(met_by) if met_by is not None else [None] * len(fixed)
    for i, (ida, ra) in enumerate(items):
        rad_a = math.hypot(ra.length_m, ra.width_m) / 2
        for idb, rb in items[i + 1 :]:
            rad_b = math.hypot(rb.length_m, rb.width_m) / 2
            if math.hypot(ra.cx - rb.cx, ra.cy - rb.cy) - rad_a - rad_b > best:
                continue
            d = rect_distance(ra, rb)
            best = min(best, d)
            if d <= 0.0:
                touching.append((ida, robot_obstacle_id(idb)))
        for rf, who in zip(fixed, only, strict=True):
            if who is not None and who != ida:
                continue
            rad_f = math.hypot(rf.length_m, rf.width_m) / 2
            if math.hypot(ra.cx - rf.cx, ra.cy - rf.cy) - rad_a - rad_f > best:
                continue
            d = rect_distance(ra, rf)
            best = min(best, d)
            if d <= 0.0:
                touching.append((ida, rf.name or rf.kind))
        near = fixtures.near(ra.cx, ra.cy, best + rad_a) if len(fixtures) else fixtures
        if len(near):
            corners = ra.corners()
            d_fix = min(
                float(
                    near.segment_distances(
                        np.array(corners[k]), np.array(corners[(k + 1) % 4])
                    ).min()
                )
                for k in range(4)
            )
            best = min(best, d_fix)
            if d_fix <= 0.0:
                touching.append((ida, "fixture"))
    return best, touching
