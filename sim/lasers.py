"""The four corner lasers, the hits the map does not explain, the free space beside a path."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim.fabmap import FabMap
from sim.geometry import CORNER_SIGNS, BoolArray, FloatArray, IntArray, RectSet, check_number
from sim.types import Pose

CLEARANCE_CAP_M = 1e3  # [m] "nothing on that side", kept finite so it survives JSON and sums


@dataclass(frozen=True, eq=False)
class LaserScan:
    """One sweep of the four corner lasers, world frame; N beams in all."""

    origins: FloatArray
    """(N, 2) where each beam starts [m]."""
    directions: FloatArray
    """(N, 2) unit direction of each beam."""
    ranges_m: FloatArray
    """(N,) measured distance [m], noise included; the rig's range where `hit` is False."""
    points: FloatArray
    """(N, 2) `origins + ranges_m * directions` [m]: the hit point where `hit` is True,
    the end of the beam's reach otherwise."""
    hit: BoolArray
    """(N,) whether something was within range."""
    scanner: IntArray
    """(N,) which corner each beam comes from (the rig's `corners_robot` order)."""


@dataclass(frozen=True)
class LaserRig:
    """Four laser scanners at the chassis' corners, each a fan centred on the corner's
    outward bisector (45° between the two sides meeting there)."""

    chassis_length_m: float = 0.80  # [m] along the robot's x axis
    chassis_width_m: float = 0.55  # [m] along the robot's y axis
    beams_per_scanner: int = 16
    fov_rad: float = 1.5 * math.pi  # [rad] fan of each scanner, 270°
    max_range_m: float = 6.0  # [m]
    range_sigma_m: float = 0.01  # [m] Gaussian noise on each measured range
    origins_robot: FloatArray = field(init=False, repr=False, compare=False)
    """(N, 2) beam origins, robot frame [m]: the corners, each repeated per beam."""
    directions_robot: FloatArray = field(init=False, repr=False, compare=False)
    """(N, 2) unit beam directions, robot frame."""
    scanner: IntArray = field(init=False, repr=False, compare=False)
    """(N,) corner index of each beam."""
    _origins_h: FloatArray = field(init=False, repr=False, compare=False)  # (3, N) columns
    _directions_t: FloatArray = field(init=False, repr=False, compare=False)  # (2, N)

    def __post_init__(self) -> None:
        for key in ("chassis_length_m", "chassis_width_m", "fov_rad", "max_range_m"):
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"LaserRig.{key} must be a positive number; got {value!r}")
        if not (
            isinstance(self.range_sigma_m, int | float)
            and math.isfinite(self.range_sigma_m)
            and self.range_sigma_m >= 0.0
        ):
            raise ValueError(
                f"LaserRig.range_sigma_m must be a non-negative number; got {self.range_sigma_m!r}"
            )
        if self.fov_rad > 2 * math.pi:
            raise ValueError(f"LaserRig.fov_rad must be at most 2π; got {self.fov_rad!r}")
        b = self.beams_per_scanner
        if isinstance(b, bool) or not (isinstance(b, int) and b >= 1):
            raise ValueError(
                f"LaserRig.beams_per_scanner must be a positive integer; "
                f"got {self.beams_per_scanner!r}"
            )
        corners = self.corners_robot()
        fan = (  # [rad] from the corner's bisector
            np.linspace(-self.fov_rad / 2, self.fov_rad / 2, b) if b > 1 else np.zeros(1)
        )
        bisectors = np.arctan2(np.sign(corners[:, 1]), np.sign(corners[:, 0]))
        angles = (bisectors[:, None] + fan[None, :]).ravel()
        origins_h = np.ones((3, 4 * b))
        origins_h[:2] = np.repeat(corners, b, axis=0).T
        directions_t = np.stack((np.cos(angles), np.sin(angles)))
        scanner = np.repeat(np.arange(4), b)
        for name, value in (
            ("_origins_h", origins_h),
            ("_directions_t", directions_t),
            ("origins_robot", origins_h[:2].T),
            ("directions_robot", directions_t.T),
            ("scanner", scanner),
        ):
            value.flags.writeable = False
            object.__setattr__(self, name, value)

    def corners_robot(self) -> FloatArray:
        """(4, 2) scanner positions, robot frame [m]: front-left, rear-left, rear-right,
        front-right (counter-clockwise, as `Rect.corners`)."""
        hl, hw = self.chassis_length_m / 2, self.chassis_width_m / 2
        return np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])

    @property
    def n_beams(self) -> int:
        return 4 * self.beams_per_scanner

    def scan(self, pose: Pose, rects: RectSet, rng: np.random.Generator | None) -> LaserScan:
        """One sweep from `pose` against `rects`; `rng=None` gives exact ranges.

        `pose` is the chassis centre in the world frame, `theta` its x axis (its length).
        The noise goes on the ranges of beams that hit something, which are then clipped
        to [0, max_range_m].
        """
        origins_h, directions_t, ranges, hit = self.ranges(pose.x, pose.y, pose.theta, rects, rng)
        points_t = directions_t * ranges
        points_t += origins_h[:2]
        return LaserScan(origins_h[:2].T, directions_t.T, ranges, points_t.T, hit, self.scanner)

    def ranges(
        self, x: float, y: float, theta: float, rects: RectSet, rng: np.random.Generator | None
    ) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
        """`scan`'s sweep from the pose (`x` [m], `y` [m], `theta` [rad]) without its hit
        points: the beams' origins (3, N) homogeneous and directions (2, N), world frame,
        their measured ranges (N,) [m] and whether each hit something (N,)."""
        c, s = math.cos(theta), math.sin(theta)
        world_from_robot = np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])
        origins_h = np.dot(world_from_robot, self._origins_h)  # (3, N), last row stays 1
        directions_t = np.dot(world_from_robot[:2, :2], self._directions_t)  # (2, N)
        ranges = rects.cast_columns(origins_h, directions_t, self.max_range_m)
        hit = ranges < self.max_range_m
        if rng is not None and self.range_sigma_m > 0.0:
            noise = rng.standard_normal(len(ranges))
            noise *= self.range_sigma_m
            noise *= hit  # a beam that sees nothing reports its range, without noise
            ranges += noise
            np.clip(ranges, 0.0, self.max_range_m, out=ranges)
        return origins_h, directions_t, ranges, hit


def unexplained_hits(scan: LaserScan, fab_map_rects: RectSet, tol_m: float = 0.08) -> BoolArray:
    """(N,) the beams whose hit point the known map does not explain.

    A hit point farther than `tol_m` [m] from every rectangle of `fab_map_rects` (pass
    `FabMap.rects`, which holds the boundary walls too) is something not on the map: a
    person, a cart, another robot.
    """
    if not tol_m >= 0.0:
        raise ValueError(f"tol_m must be non-negative; got {tol_m}")
    return unexplained(scan.points, scan.hit, fab_map_rects, tol_m)


def unexplained(points: FloatArray, hit: BoolArray, rects: RectSet, tol_m: float) -> BoolArray:
    """`unexplained_hits` of the hit points `points` (N, 2) [m] where `hit` (N,) holds,
    the arguments unchecked (a sweep's own arrays, `LaserRig.ranges`')."""
    if not np.any(hit):
        return np.zeros(len(hit), dtype=bool)
    far = rects.distance(points) > tol_m
    return np.asarray(hit & far)


def lateral_clearance(
    fab_map: FabMap,
    origin: Sequence[float] | FloatArray,
    path_dir_rad: float,
    s_from_m: float,
    s_to_m: float,
    e_from_m: float,
    side: int,
) -> float:
    """Free lateral distance [m] from the map, beside a stretch of straight path.

    Path frame: origin at `origin` (world [m]), s along `path_dir_rad`, e to the left.
    Returns how far one can move from lateral coordinate `e_from_m` towards `side`
    (+1 left, -1 right) before meeting any fixture or the bounds, over the whole window
    s in [`s_from_m`, `s_to_m`]: the smallest gap to any fixture that has a part in the
    window on that side; 0 if a fixture covers e = `e_from_m` somewhere in the window.
    Exact: each rectangle is clipped to the window before its lateral extent is taken.
    Capped at `CLEARANCE_CAP_M` when nothing is there.
    """
    if side not in (1, -1):
        raise ValueError(f"side must be +1 (left) or -1 (right); got {side!r}")
    s_lo, s_hi = (check_number(v, k) for k, v in (("s_from_m", s_from_m), ("s_to_m", s_to_m)))
    if s_lo > s_hi:
        raise ValueError(f"s_from_m must not exceed s_to_m; got {s_from_m} > {s_to_m}")
    e0 = check_number(e_from_m, "e_from_m")
    ox, oy = (check_number(v, f"origin[{i}]") for i, v in enumerate(origin))
    heading = check_number(path_dir_rad, "path_dir_rad")
    one = lateral_clearances(
        fab_map, (ox, oy), heading, np.array([s_lo]), np.array([s_hi]), e0, side
    )
    return float(one[0])


def lateral_clearances(
    fab_map: FabMap,
    origin: Sequence[float],
    path_dir_rad: float,
    s_from_m: FloatArray,
    s_to_m: FloatArray,
    e_from_m: float,
    side: int,
    rects: RectSet | None = None,
) -> FloatArray:
    """`lateral_clearance` for many windows [s_from_m[k], s_to_m[k]] of one path at once
    (the forecast asks it of every metre of a route); the arguments are not checked here.
    `rects`: the map's rectangles to look at, when the caller has culled them (a window's
    clearance is then the same wherever it is below the distance culled at).

    Candidate points of (rectangle ∩ window): corners inside the window, and the crossings
    of each edge with the window's two end lines."""
    if side not in (1, -1):
        raise ValueError(f"side must be +1 (left) or -1 (right); got {side!r}")
    s_lo = np.asarray(s_from_m, dtype=float)[:, None, None]  # (S, 1, 1)
    s_hi = np.asarray(s_to_m, dtype=float)[:, None, None]
    ox, oy = float(origin[0]), float(origin[1])
    rects = fab_map.rects if rects is None else rects
    if len(rects.centers) == 0:
        return np.full(s_lo.shape[0], CLEARANCE_CAP_M)
    local = np.array(CORNER_SIGNS)[None, :, :] * rects.half_sizes[:, None, :]
    c, s = rects.cos_yaw[:, None], rects.sin_yaw[:, None]
    wx = rects.centers[:, 0:1] + c * local[..., 0] - s * local[..., 1] - ox
    wy = rects.centers[:, 1:2] + s * local[..., 0] + c * local[..., 1] - oy
    ch, sh = math.cos(path_dir_rad), math.sin(path_dir_rad)
    ps = (ch * wx + sh * wy)[None]  # (1, M, 4)
    pe = (side * (-sh * wx + ch * wy))[None]
    e_ref = side * e_from_m
    inside = (ps >= s_lo) & (ps <= s_hi)
    lo = np.where(inside, pe, np.inf).min(axis=2)
    hi = np.where(inside, pe, -np.inf).max(axis=2)
    ps1, pe1 = np.roll(ps, -1, axis=2), np.roll(pe, -1, axis=2)
    ds = ps1 - ps
    for line in (s_lo, s_hi):
        crosses = ((ps - line) * (ps1 - line) <= 0.0) & (ds != 0.0)
        t = np.divide(line - ps, ds, out=np.zeros(np.broadcast(line, ds).shape), where=ds != 0.0)
        e_cross = pe + t * (pe1 - pe)
        lo = np.minimum(lo, np.where(crosses, e_cross, np.inf).min(axis=2))
        hi = np.maximum(hi, np.where(crosses, e_cross, -np.inf).max(axis=2))
    beyond = hi > e_ref  # (S, M)
    gap: FloatArray = np.where(beyond, np.maximum(lo - e_ref, 0.0), CLEARANCE_CAP_M).min(axis=1)
    return np.minimum(gap, CLEARANCE_CAP_M)
