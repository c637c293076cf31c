"""Oriented rectangles packed for vectorised queries (ray casts, distances) and their checks."""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim.types import Rect

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]

# A segment whose direction component is below this is parallel to that slab: capping
# the inverse at 1e12 keeps every slab parameter finite (no inf - inf = nan).
_MIN_DIRECTION = 1e-12
CORNER_SIGNS = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))  # counter-clockwise


def check_number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where} must be a number; got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{where} must be finite; got {value!r}")
    return float(value)


def homogeneous(points: FloatArray) -> FloatArray:
    """(3, N) points (N, 2) as columns with a row of ones, for one matrix product."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    out = np.empty((3, len(pts)))
    out[:2] = pts.T
    out[2] = 1.0
    return out


ROW_LEN = 19  # float64 in a rectangle's row: centre 2, radius 1, axes 2 x 2, slabs 4 x 3
_ROW = struct.Struct(f"={ROW_LEN}d")  # native float64, as numpy reads them


def rect_row(rect: Rect) -> bytes:
    """One rectangle packed as one row of `ROW_LEN` float64 (native byte order): centre
    (x, y) [m], half diagonal [m], unit axes u then v, and the four slabs (low u, low v,
    high u, high v, each (a, b, c) as in `RectSet.slabs`), by the very operations of
    `RectSet.from_rects`, so the same bits. Bytes, because a scene's rows are joined into
    one array at once (`RectSet.from_rows`)."""
    c, s = float(np.cos(rect.yaw)), float(np.sin(rect.yaw))  # numpy's, as from_rects
    cx, cy = rect.cx, rect.cy
    hl, hw = rect.length_m / 2, rect.width_m / 2
    u = c * cx + s * cy  # the centre's own coordinates
    v = -s * cx + c * cy
    return _ROW.pack(
        *(cx, cy, math.sqrt(hl * hl + hw * hw)),
        *(c, s, -s, c),
        *(-c, -s, u - hl, s, -c, v - hw),
        *(-c, -s, u + hl, s, -c, v + hw),
    )


@dataclass(frozen=True, eq=False)
class RectSet:
    """M oriented rectangles packed for vectorised queries: build once, query every cycle.

    Build it with `from_rects` or `from_arrays`, which pack the arrays below; the set
    makes them read-only. Axis 0 of the packed arrays runs over a rectangle's own axes,
    u (along its length) then v (along its width).
    """

    centers: FloatArray
    """(M, 2) centres, world frame [m]."""
    radius: FloatArray
    """(M,) half diagonals: each rectangle lies in this circle round its centre [m]."""
    axes: FloatArray
    """(2, M, 2) unit axes u and v of each rectangle, world frame."""
    slabs: FloatArray
    """(4, M, 3): `slabs @ (x, y, 1)` is, for the low u, low v, high u and high v side of
    each rectangle, the side's own coordinate minus that of the point (x, y) [m]."""

    def __post_init__(self) -> None:
        for array in (self.centers, self.radius, self.axes, self.slabs):
            array.flags.writeable = False

    @classmethod
    def from_arrays(
        cls,
        centers: FloatArray,
        cos_yaw: FloatArray,
        sin_yaw: FloatArray,
        half_sizes: FloatArray,
    ) -> RectSet:
        """Pack centres (M, 2) [m], cos and sin of yaw (M,), half sizes (M, 2) [m]."""
        centers = np.array(centers, dtype=float).reshape(-1, 2)
        c = np.asarray(cos_yaw, dtype=float).reshape(-1)
        s = np.asarray(sin_yaw, dtype=float).reshape(-1)
        half_sizes = np.asarray(half_sizes, dtype=float).reshape(-1, 2)
        m = len(centers)
        if not (len(c) == len(s) == len(half_sizes) == m):
            raise ValueError(
                "centers (M, 2), cos_yaw (M,), sin_yaw (M,) and half_sizes (M, 2) must agree "
                f"on M; got {len(centers)}, {len(c)}, {len(s)}, {len(half_sizes)}"
            )
        axes = np.empty((2, m, 2))
        axes[0, :, 0], axes[0, :, 1] = c, s  # u = c x + s y
        axes[1, :, 0], axes[1, :, 1] = -s, c  # v = -s x + c y
        own = np.einsum("amk,mk->am", axes, centers)  # (2, M) centre's own (u, v)
        half = half_sizes.T  # (2, M)
        slabs = np.empty((4, m, 3))
        slabs[:2, :, :2] = slabs[2:, :, :2] = -axes
        slabs[:2, :, 2] = own - half
        slabs[2:, :, 2] = own + half
        radius = np.sqrt(np.einsum("mk,mk->m", half_sizes, half_sizes))
        return cls(centers, radius, axes, slabs)

    @classmethod
    def from_rects(cls, rects: Sequence[Rect]) -> RectSet:
        """Pack `rects`; an empty sequence gives an empty set (every ray misses)."""
        centers = np.array([(r.cx, r.cy) for r in rects], dtype=float).reshape(-1, 2)
        yaw = np.array([r.yaw for r in rects], dtype=float)
        half = np.array([(r.length_m / 2, r.width_m / 2) for r in rects], dtype=float)
        return cls.from_arrays(centers, np.cos(yaw), np.sin(yaw), half.reshape(-1, 2))

    @classmethod
    def from_rows(cls, rows: bytes) -> RectSet:
        """The rectangles of `rows`, rows of `rect_row` joined, unchecked: read-only views
        into one array (the ray cast copies them once into its own layout)."""
        a = np.frombuffer(rows).reshape(-1, ROW_LEN)
        m = len(a)
        axes = a[:, 3:7].reshape(m, 2, 2).transpose(1, 0, 2)
        return cls(a[:, 0:2], a[:, 2], axes, a[:, 7:].reshape(m, 4, 3).transpose(1, 0, 2))

    def rows(self) -> bytes:
        """This set's rectangles as rows of `rect_row` joined (`from_rows` reads them)."""
        a = np.empty((len(self), ROW_LEN))
        a[:, 0:2] = self.centers
        a[:, 2] = self.radius
        a[:, 3:7] = self.axes.transpose(1, 0, 2).reshape(-1, 4)
        a[:, 7:] = self.slabs.transpose(1, 0, 2).reshape(-1, 12)
        return a.tobytes()

    def __len__(self) -> int:
        return len(self.centers)

    @property
    def cos_yaw(self) -> FloatArray:
        """(M,) cosine of each rectangle's yaw."""
        return self.axes[0, :, 0]

    @property
    def sin_yaw(self) -> FloatArray:
        """(M,) sine of each rectangle's yaw."""
        return self.axes[0, :, 1]

    @property
    def half_sizes(self) -> FloatArray:
        """(M, 2) half length and half width [m]."""
        return np.asarray((self.slabs[2:, :, 2] - self.slabs[:2, :, 2]).T / 2)

    def subset(self, index: IntArray | BoolArray) -> RectSet:
        """The rectangles picked by `index`, integer indices or an (M,) mask, in order."""
        idx: IntArray = np.flatnonzero(index) if index.dtype == bool else index.astype(np.intp)
        return RectSet(
            np.take(self.centers, idx, axis=0),
            np.take(self.radius, idx),
            np.take(self.axes, idx, axis=1),
            np.take(self.slabs, idx, axis=1),
        )

    def merged(self, other: RectSet) -> RectSet:
        """This set followed by `other`: the map's fixtures plus the obstacles of the moment."""
        return RectSet(
            np.concatenate((self.centers, other.centers)),
            np.concatenate((self.radius, other.radius)),
            np.concatenate((self.axes, other.axes), axis=1),
            np.concatenate((self.slabs, other.slabs), axis=1),
        )

    def near(self, x: float, y: float, radius_m: float) -> RectSet:
        """The rectangles that may come within `radius_m` [m] of (x, y): cheap culling.

        Tests each rectangle's bounding circle, so it keeps a few more than needed and
        never too few. For the lasers pass their range plus the chassis' half diagonal.
        """
        offset = self.centers - (x, y)
        gap2 = np.einsum("mk,mk->m", offset, offset)
        reach = self.radius + radius_m
        return self.subset(np.flatnonzero(gap2 <= reach * reach))

    def _sides_minus(self, points_h: FloatArray) -> FloatArray:
        """(4, M, N) each side's own coordinate minus that of each point (3, N) homogeneous
        [m]; `np.dot` on the flat (4M, 3) view, which BLAS takes."""
        m = len(self)
        t = np.dot(self.slabs.reshape(4 * m, 3), points_h)
        return np.asarray(t).reshape(4, m, points_h.shape[1])

    def outside(self, points_h: FloatArray) -> FloatArray:
        """(2, M, N) how far each point (3, N) homogeneous lies outside each rectangle's u
        and v slab [m]; 0 inside the slab."""
        t = self._sides_minus(points_h)
        excess = np.maximum(t[:2], -t[2:])
        np.maximum(excess, 0.0, out=excess)
        return excess

    def distances(self, points: FloatArray) -> FloatArray:
        """(M, N) Euclidean distance [m] from each rectangle to each point (N, 2); 0 inside."""
        excess = self.outside(homogeneous(points))
        excess *= excess
        return np.asarray(np.sqrt(excess[0] + excess[1]))

    def distance(self, points: FloatArray) -> FloatArray:
        """(N,) distance [m] from each point (N, 2) to the nearest rectangle; inf if none."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(self) == 0:
            return np.full(len(pts), np.inf)
        return np.asarray(self.distances(pts).min(axis=0))

    def cast(self, origins: FloatArray, directions: FloatArray, max_range_m: float) -> FloatArray:
        """(N,) distance [m] along each ray to the first rectangle it meets, at most `max_range_m`.

        `origins` and `directions` are (N, 2), world frame; directions must be unit vectors
        (otherwise distances come in multiples of their length). A ray that starts inside
        or on the edge of a rectangle returns 0; a ray that meets nothing, `max_range_m`.
        """
        origins = np.asarray(origins, dtype=float)
        directions = np.asarray(directions, dtype=float)
        if origins.shape != directions.shape or origins.ndim != 2 or origins.shape[1] != 2:
            raise ValueError(
                "origins and directions must both have shape (N, 2); got "
                f"{origins.shape} and {directions.shape}"
            )
        if not max_range_m > 0.0:
            raise ValueError(f"max_range_m must be positive; got {max_range_m}")
        return self.cast_columns(homogeneous(origins), directions.T, max_range_m)

    def cast_columns(
        self, origins_h: FloatArray, directions_t: FloatArray, max_range_m: float
    ) -> FloatArray:
        """`cast` on rays as columns, unchecked: origins (3, N) homogeneous (last row 1),
        directions (2, N); the form the laser rig produces without a copy."""
        m = len(self)
        if m == 0:
            return np.full(origins_h.shape[1], float(max_range_m))
        # Slab method in each rectangle's frame; rectangles along axis 1, rays along axis 2,
        # so the final reduction runs over contiguous rows.
        n = origins_h.shape[1]
        t = self._sides_minus(origins_h)  # (4, M, N) side - ray origin, own coordinates
        # A ray parallel to a slab divides by zero (or overflows): inf keeps the test right
        # (inside the slab: (-inf, inf); outside it: both sides at the same infinity), and the
        # nan of an origin exactly on a side is dropped by fmin/fmax, which keep the other.
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            inv = np.dot(self.axes.reshape(2 * m, 2), directions_t).reshape(2, m, n)
            np.divide(1.0, inv, out=inv)
            low, high = t[:2], t[2:]
            low *= inv  # ray parameter at each side
            high *= inv
            enter = np.fmin(low, high)
            leave = np.fmax(low, high, out=high)
        near = np.maximum(enter[0], enter[1])  # inside both slabs from here (or from the
        np.maximum(near, 0.0, out=near)  # start, for a ray that starts inside)...
        far = np.minimum(leave[0], leave[1])  # ...until here
        np.putmask(near, far < near, max_range_m)  # misses, and boxes behind the ray
        out = near.min(axis=0)
        np.minimum(out, max_range_m, out=out)
        return np.asarray(out)

    def segment_distances(self, p0: FloatArray, p1: FloatArray) -> FloatArray:
        """(M,) Euclidean distance [m] from the segment p0→p1 (each (2,), world) to each
        rectangle; 0 where the segment crosses it."""
        ends = np.stack((np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)))
        t = self._sides_minus(homogeneous(ends))  # (4, M, 2)
        local = -(t[:2] + t[2:]) / 2  # (2, M, 2) both ends, from each centre, own axes
        a = local[:, :, 0].T  # (M, 2)
        b = local[:, :, 1].T
        d = b - a
        h = self.half_sizes
        # Does the segment cross the box? Slab clip of its parameter to [0, 1].
        inv_abs = 1.0 / np.maximum(np.abs(d), _MIN_DIRECTION)
        q = np.copysign(inv_abs, d) * a
        r = inv_abs * h
        t_near = np.maximum((-(r + q)).max(axis=1), 0.0)
        t_far = np.minimum((r - q).min(axis=1), 1.0)
        crosses = t_near <= t_far
        # If not, the nearest pair is an end of the segment and the box, or a corner of the
        # box and the segment (both are convex).
        end_a = np.linalg.norm(np.maximum(np.abs(a) - h, 0.0), axis=1)
        end_b = np.linalg.norm(np.maximum(np.abs(b) - h, 0.0), axis=1)
        corners = np.array(CORNER_SIGNS)[None, :, :] * h[:, None, :]  # (M, 4, 2)
        dd = np.einsum("mk,mk->m", d, d)
        rel = corners - a[:, None, :]
        t = np.einsum("mck,mk->mc", rel, d) / np.maximum(dd, 1e-300)[:, None]
        np.clip(t, 0.0, 1.0, out=t)
        gap = a[:, None, :] + t[:, :, None] * d[:, None, :] - corners
        corner = np.linalg.norm(gap, axis=2).min(axis=1)
        dist = np.minimum(np.minimum(end_a, end_b), corner)
        return np.asarray(np.where(crosses, 0.0, dist))
