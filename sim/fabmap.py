"""The fab floor: its bounds and fixed fixtures, loaded from JSON and validated."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from sim.geometry import FloatArray, RectSet, check_number
from sim.types import Rect

FIXTURE_KINDS: tuple[str, ...] = ("equipment", "wall")

_MAP_KEYS = frozenset({"name", "bounds", "fixtures"})
_FIXTURE_KEYS = frozenset({"name", "kind", "cx", "cy", "length_m", "width_m", "yaw"})
_FIXTURE_REQUIRED = _FIXTURE_KEYS - {"yaw"}


def _valid_geometry(
    name: object, bounds: Sequence[object], fixtures: Sequence[Rect]
) -> tuple[float, float, float, float]:
    """The bounds as floats, once the name, bounds and fixtures are known to make a floor."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"name must be a non-empty string; got {name!r}")
    if not isinstance(bounds, list | tuple) or len(bounds) != 4:
        raise ValueError(f"bounds must be a list [xmin, ymin, xmax, ymax]; got {bounds!r}")
    xmin, ymin, xmax, ymax = (check_number(v, f"bounds[{i}]") for i, v in enumerate(bounds))
    if not (xmin < xmax and ymin < ymax):
        raise ValueError(
            "bounds must be ordered as [xmin, ymin, xmax, ymax] with xmin < xmax and "
            f"ymin < ymax; got {list(bounds)}"
        )
    slack = 1e-9  # [m] for fixtures flush with the bounds after rounding
    for i, f in enumerate(fixtures):
        where = f"fixtures[{i}] ({f.name!r})"
        for key in ("cx", "cy", "length_m", "width_m", "yaw"):
            check_number(getattr(f, key), f"{where}.{key}")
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
        excess = self.rects.outside(np.array([[x], [y], [1.0]]))[:, :n, 0]  # (2, n) [m]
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
            key: check_number(fd[key], f"{where}.{key}")
            for key in ("cx", "cy", "length_m", "width_m")
        }
        yaw = check_number(fd.get("yaw", 0.0), f"{where}.yaw")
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
