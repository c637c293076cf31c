"""The fab floor: the map of fixed equipment, ray casting, the four corner lasers, free space."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sim.types import Pose, Rect

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]

FIXTURE_KINDS: tuple[str, ...] = ("equipment", "wall")
CLEARANCE_CAP_M = 1e3  # [m] "nothing on that side", kept finite so it survives JSON and sums

# A segment whose direction component is below this is parallel to that slab: capping
# the inverse at 1e12 keeps every slab parameter finite (no inf - inf = nan).
_MIN_DIRECTION = 1e-12
_CORNER_SIGNS = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))  # counter-clockwise

_MAP_KEYS = frozenset({"name", "bounds", "fixtures"})
_FIXTURE_KEYS = frozenset({"name", "kind", "cx", "cy", "length_m", "width_m", "yaw"})
_FIXTURE_REQUIRED = _FIXTURE_KEYS - {"yaw"}


# --------------------------------------------------------------------------- rectangle sets


def _homogeneous(points: FloatArray) -> FloatArray:
    """(3, N) points (N, 2) as columns with a row of ones, for one matrix product."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    out = np.empty((3, len(pts)))
    out[:2] = pts.T
    out[2] = 1.0
    return out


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

    def _outside(self, points_h: FloatArray) -> FloatArray:
        """(2, M, N) how far each point (3, N) homogeneous lies outside each rectangle's u
        and v slab [m]; 0 inside the slab."""
        t = self._sides_minus(points_h)
        excess = np.maximum(t[:2], -t[2:])
        np.maximum(excess, 0.0, out=excess)
        return excess

    def distances(self, points: FloatArray) -> FloatArray:
        """(M, N) Euclidean distance [m] from each rectangle to each point (N, 2); 0 inside."""
        excess = self._outside(_homogeneous(points))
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
        return self.cast_columns(_homogeneous(origins), directions.T, max_range_m)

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
        t = self._sides_minus(_homogeneous(ends))  # (4, M, 2)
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
        corners = np.array(_CORNER_SIGNS)[None, :, :] * h[:, None, :]  # (M, 4, 2)
        dd = np.einsum("mk,mk->m", d, d)
        rel = corners - a[:, None, :]
        t = np.einsum("mck,mk->mc", rel, d) / np.maximum(dd, 1e-300)[:, None]
        np.clip(t, 0.0, 1.0, out=t)
        gap = a[:, None, :] + t[:, :, None] * d[:, None, :] - corners
        corner = np.linalg.norm(gap, axis=2).min(axis=1)
        dist = np.minimum(np.minimum(end_a, end_b), corner)
        return np.asarray(np.where(crosses, 0.0, dist))


# --------------------------------------------------------------------------- fab map


def _check_number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where} must be a number; got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{where} must be finite; got {value!r}")
    return float(value)


def _valid_geometry(
    name: object, bounds: Sequence[object], fixtures: Sequence[Rect]
) -> tuple[float, float, float, float]:
    """The bounds as floats, once the name, bounds and fixtures are known to make a floor."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"name must be a non-empty string; got {name!r}")
    if not isinstance(bounds, list | tuple) or len(bounds) != 4:
        raise ValueError(f"bounds must be a list [xmin, ymin, xmax, ymax]; got {bounds!r}")
    xmin, ymin, xmax, ymax = (_check_number(v, f"bounds[{i}]") for i, v in enumerate(bounds))
    if not (xmin < xmax and ymin < ymax):
        raise ValueError(
            "bounds must be ordered as [xmin, ymin, xmax, ymax] with xmin < xmax and "
            f"ymin < ymax; got {list(bounds)}"
        )
    slack = 1e-9  # [m] for fixtures flush with the bounds after rounding
    for i, f in enumerate(fixtures):
        where = f"fixtures[{i}] ({f.name!r})"
        for key in ("cx", "cy", "length_m", "width_m", "yaw"):
            _check_number(getattr(f, key), f"{where}.{key}")
        for key in ("length_m", "width_m"):
            if not getattr(f, key) > 0.0:
                raise ValueError(
                    f"{where}.{key} must be a positive size in metres; got {getattr(f, key)}"
                )
        if f.kind not in FIXTURE_KINDS:
            raise ValueError(
                f"{where}.kind must be one of {', '.join(FIXTURE_KINDS)}; got {f.kind!r}"
            )
        for x, y in f.corners():
            if not (xmin - slack <= x <= xmax + slack and ymin - slack <= y <= ymax + slack):
                raise ValueError(
                    f"{where} reaches ({x:.3f}, {y:.3f}), outside the bounds {list(bounds)}: "
                    "move it (cx, cy), shrink it or widen the bounds"
                )
    return xmin, ymin, xmax, ymax


@dataclass(frozen=True)
class FabMap:
    """A fab floor: its rectangular bounds and the fixed fixtures (equipment and walls) on it.

    Outside the bounds counts as wall: every query treats the bounds as the floor's edge.
    """

    name: str
    bounds: tuple[float, float, float, float]
    """(xmin, ymin, xmax, ymax), world frame [m]."""
    fixtures: tuple[Rect, ...] = ()
    rects: RectSet = field(init=False, repr=False, compare=False)
    """The fixtures followed by the four boundary walls of `walls()`, packed."""

    def __post_init__(self) -> None:
        try:
            bounds = _valid_geometry(self.name, self.bounds, self.fixtures)
        except ValueError as exc:
            raise ValueError(f"map {self.name!r}: {exc}") from None
        object.__setattr__(self, "bounds", bounds)
        object.__setattr__(self, "fixtures", tuple(self.fixtures))
        object.__setattr__(self, "rects", RectSet.from_rects(self.fixtures + self.walls()))

    def walls(self) -> tuple[Rect, ...]:
        """Four thick walls just outside the bounds, overlapping at the corners.

        Each is as thick as the floor's larger side, so anything not too far outside the
        bounds is inside a wall.
        """
        xmin, ymin, xmax, ymax = self.bounds
        w, h = xmax - xmin, ymax - ymin
        t = max(w, h)  # [m] thickness
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        return (
            Rect(cx, ymax + t / 2, w + 2 * t, t, kind="wall", name="bounds north"),
            Rect(cx, ymin - t / 2, w + 2 * t, t, kind="wall", name="bounds south"),
            Rect(xmax + t / 2, cy, t, h + 2 * t, kind="wall", name="bounds east"),
            Rect(xmin - t / 2, cy, t, h + 2 * t, kind="wall", name="bounds west"),
        )

    def in_bounds(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) [m] lies inside the bounds, at least `margin` [m] from their edge."""
        xmin, ymin, xmax, ymax = self.bounds
        return xmin + margin <= x <= xmax - margin and ymin + margin <= y <= ymax - margin

    def is_free(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) [m] is in bounds (by `margin`) and outside every fixture grown by
        `margin` [m] on each side (grown as a rectangle, as `Rect.contains` does)."""
        if not self.in_bounds(x, y, margin):
            return False
        n = len(self.fixtures)
        if n == 0:
            return True
        excess = self.rects._outside(np.array([[x], [y], [1.0]]))[:, :n, 0]  # (2, n) [m]
        return not bool(np.any((excess[0] <= margin) & (excess[1] <= margin)))

    def segment_is_free(
        self,
        p0: Sequence[float] | FloatArray,
        p1: Sequence[float] | FloatArray,
        half_width_m: float,
    ) -> bool:
        """Whether a robot of radius `half_width_m` [m] moving straight from p0 to p1 [m]
        stays in bounds and touches no fixture.

        The corridor is the segment grown by `half_width_m` in every direction (rounded
        ends); it is free when every fixture is farther than `half_width_m` from the segment.
        """
        if not half_width_m >= 0.0:
            raise ValueError(f"half_width_m must be non-negative; got {half_width_m}")
        a = np.asarray(p0, dtype=float)
        b = np.asarray(p1, dtype=float)
        if a.shape != (2,) or b.shape != (2,):
            raise ValueError(f"p0 and p1 must be (x, y) points; got {p0!r} and {p1!r}")
        # The bounds are convex: the whole segment is in if both ends are.
        if not (
            self.in_bounds(a[0], a[1], half_width_m) and self.in_bounds(b[0], b[1], half_width_m)
        ):
            return False
        n = len(self.fixtures)
        if n == 0:
            return True
        return bool(np.all(self.rects.segment_distances(a, b)[:n] > half_width_m))

    def to_dict(self) -> dict[str, Any]:
        """The map's JSON shape, as `map_from_dict` reads it."""
        return {
            "name": self.name,
            "bounds": list(self.bounds),
            "fixtures": [
                {
                    "name": f.name,
                    "kind": f.kind,
                    "cx": f.cx,
                    "cy": f.cy,
                    "length_m": f.length_m,
                    "width_m": f.width_m,
                    "yaw": f.yaw,
                }
                for f in self.fixtures
            ],
        }


def _check_keys(
    obj: Mapping[str, Any], allowed: frozenset[str], required: frozenset[str], where: str, what: str
) -> None:
    """Reject unknown keys and missing required ones, naming them."""
    unknown = sorted(set(obj) - allowed)
    if unknown:
        raise ValueError(
            f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; "
            f"{what} has only {', '.join(sorted(allowed))}"
        )
    missing = sorted(required - set(obj))
    if missing:
        raise ValueError(f"{where}: missing key(s) {', '.join(map(repr, missing))}")


def map_from_dict(data: object, source: str = "map") -> FabMap:
    """A validated `FabMap` from its JSON shape; `source` names it in error messages.

    Shape: `{"name", "bounds": [xmin, ymin, xmax, ymax], "fixtures": [{"name", "kind",
    "cx", "cy", "length_m", "width_m", "yaw"}]}`, lengths in metres, yaw in radians
    (optional, default 0).
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: a map must be a JSON object; got {type(data).__name__}")
    _check_keys(data, _MAP_KEYS, _MAP_KEYS, source, "a map")
    fixtures_data = data["fixtures"]
    if not isinstance(fixtures_data, list | tuple):
        raise ValueError(f"{source}: fixtures must be a list; got {type(fixtures_data).__name__}")
    fixtures = []
    for i, fd in enumerate(fixtures_data):
        where = f"{source}: fixtures[{i}]"
        if not isinstance(fd, Mapping):
            raise ValueError(f"{where} must be an object; got {fd!r}")
        _check_keys(fd, _FIXTURE_KEYS, _FIXTURE_REQUIRED, where, "a fixture")
        fname = fd["name"]
        if not isinstance(fname, str):
            raise ValueError(f"{where}.name must be a string; got {fname!r}")
        kind = fd["kind"]
        if kind not in FIXTURE_KINDS:
            raise ValueError(
                f"{where}.kind must be one of {', '.join(FIXTURE_KINDS)}; got {kind!r}"
            )
        values = {
            key: _check_number(fd[key], f"{where}.{key}")
            for key in ("cx", "cy", "length_m", "width_m")
        }
        yaw = _check_number(fd.get("yaw", 0.0), f"{where}.yaw")
        fixtures.append(Rect(**values, yaw=yaw, kind=kind, name=fname))
    try:
        bounds = _valid_geometry(data["name"], data["bounds"], fixtures)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    return FabMap(name=data["name"], bounds=bounds, fixtures=tuple(fixtures))


def builtin_map_names() -> tuple[str, ...]:
    """The maps shipped with the package, loadable by name."""
    folder = resources.files("sim") / "maps"
    return tuple(
        sorted(p.name.removesuffix(".json") for p in folder.iterdir() if p.name.endswith(".json"))
    )


def load_map(name_or_path: str) -> FabMap:
    """A built-in map by name (`"paper"`, `"open"`) or a map JSON file by path, validated."""
    known = builtin_map_names()
    if name_or_path in known:
        source = f"built-in map {name_or_path!r}"
        text = (resources.files("sim") / "maps" / f"{name_or_path}.json").read_text("utf-8")
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(
                f"unknown map {name_or_path!r}: not a built-in map "
                f"(known: {', '.join(known)}) and no such file"
            )
        source = f"map file {str(path)!r}"
        text = path.read_text("utf-8")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{source}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    return map_from_dict(data, source)


# --------------------------------------------------------------------------- lasers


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
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        world_from_robot = np.array([[c, -s, pose.x], [s, c, pose.y], [0.0, 0.0, 1.0]])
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
        points_t = directions_t * ranges
        points_t += origins_h[:2]
        return LaserScan(origins_h[:2].T, directions_t.T, ranges, points_t.T, hit, self.scanner)


def unexplained_hits(scan: LaserScan, fab_map_rects: RectSet, tol_m: float = 0.08) -> BoolArray:
    """(N,) the beams whose hit point the known map does not explain.

    A hit point farther than `tol_m` [m] from every rectangle of `fab_map_rects` (pass
    `FabMap.rects`, which holds the boundary walls too) is something not on the map: a
    person, a cart, another robot.
    """
    if not tol_m >= 0.0:
        raise ValueError(f"tol_m must be non-negative; got {tol_m}")
    if not np.any(scan.hit):
        return np.zeros(len(scan.hit), dtype=bool)
    far = fab_map_rects.distance(scan.points) > tol_m
    return np.asarray(scan.hit & far)


# --------------------------------------------------------------------------- free space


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
    s_lo, s_hi = (_check_number(v, k) for k, v in (("s_from_m", s_from_m), ("s_to_m", s_to_m)))
    if s_lo > s_hi:
        raise ValueError(f"s_from_m must not exceed s_to_m; got {s_from_m} > {s_to_m}")
    e0 = _check_number(e_from_m, "e_from_m")
    ox, oy = (_check_number(v, f"origin[{i}]") for i, v in enumerate(origin))
    heading = _check_number(path_dir_rad, "path_dir_rad")
    rects = fab_map.rects
    # Corners of every rectangle in the path frame: (M, 4).
    local = (
        np.array(_CORNER_SIGNS)[None, :, :] * rects.half_sizes[:, None, :]
    )  # (M, 4, 2) own frame
    c, s = rects.cos_yaw[:, None], rects.sin_yaw[:, None]
    wx = rects.centers[:, 0:1] + c * local[..., 0] - s * local[..., 1] - ox
    wy = rects.centers[:, 1:2] + s * local[..., 0] + c * local[..., 1] - oy
    ch, sh = math.cos(heading), math.sin(heading)
    ps = ch * wx + sh * wy
    pe = side * (-sh * wx + ch * wy)  # lateral coordinate, positive towards `side`
    e_ref = side * e0
    # Candidate points of (rectangle ∩ window): corners inside the window, and the
    # crossings of each edge with the window's two end lines.
    inside = (ps >= s_lo) & (ps <= s_hi)
    lo = np.where(inside, pe, np.inf).min(axis=1)
    hi = np.where(inside, pe, -np.inf).max(axis=1)
    ps1, pe1 = np.roll(ps, -1, axis=1), np.roll(pe, -1, axis=1)
    ds = ps1 - ps
    for line in (s_lo, s_hi):
        crosses = ((ps - line) * (ps1 - line) <= 0.0) & (ds != 0.0)
        t = np.divide(line - ps, ds, out=np.zeros_like(ds), where=ds != 0.0)
        e_cross = pe + t * (pe1 - pe)
        lo = np.minimum(lo, np.where(crosses, e_cross, np.inf).min(axis=1))
        hi = np.maximum(hi, np.where(crosses, e_cross, -np.inf).max(axis=1))
    beyond = hi > e_ref  # has a part in the window on `side` of e_from
    if not np.any(beyond):
        return CLEARANCE_CAP_M
    gap = float(np.maximum(lo[beyond] - e_ref, 0.0).min())
    return min(gap, CLEARANCE_CAP_M)
