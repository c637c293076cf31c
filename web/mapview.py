"""The floor the dashboard shows: the map's name, bounds and fixtures, from a map object or a
snapshot's `map`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol


class FixtureLike(Protocol):
    """A map fixture: what the dashboard needs of `sim.types.Rect`."""

    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def length_m(self) -> float: ...
    @property
    def width_m(self) -> float: ...
    @property
    def yaw(self) -> float: ...
    @property
    def kind(self) -> str: ...
    @property
    def name(self) -> str: ...


class FabMapLike(Protocol):
    """A fab map: what the dashboard needs of `sim.fabmap.FabMap`."""

    @property
    def name(self) -> str: ...
    @property
    def bounds(self) -> tuple[float, float, float, float]: ...
    @property
    def fixtures(self) -> Sequence[FixtureLike]: ...


@dataclass(frozen=True, slots=True)
class Fixture:
    """A fixture as the scene draws it (from a map object or a snapshot's `map` dict)."""

    cx: float  # [m] centre, world frame
    cy: float  # [m]
    length_m: float  # [m] along its own x axis
    width_m: float  # [m] along its own y axis
    yaw: float = 0.0  # [rad]
    kind: str = "equipment"
    name: str = ""


@dataclass(frozen=True, slots=True)
class MapView:
    """The floor the scene shows: its name, bounds (xmin, ymin, xmax, ymax) [m], fixtures."""

    name: str
    bounds: tuple[float, float, float, float]
    fixtures: tuple[Fixture, ...]

    @staticmethod
    def from_map(fab_map: FabMapLike) -> MapView:
        xmin, ymin, xmax, ymax = (float(v) for v in fab_map.bounds)
        return MapView(
            name=str(fab_map.name),
            bounds=(xmin, ymin, xmax, ymax),
            fixtures=tuple(
                Fixture(
                    float(f.cx),
                    float(f.cy),
                    float(f.length_m),
                    float(f.width_m),
                    float(f.yaw),
                    str(f.kind),
                    str(f.name),
                )
                for f in fab_map.fixtures
            ),
        )

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> MapView:
        """From `sim.fabmap.FabMap.to_dict()`, as a snapshot's `map` carries it."""
        xmin, ymin, xmax, ymax = (float(v) for v in d["bounds"])
        return MapView(
            name=str(d["name"]),
            bounds=(xmin, ymin, xmax, ymax),
            fixtures=tuple(
                Fixture(
                    float(f["cx"]),
                    float(f["cy"]),
                    float(f["length_m"]),
                    float(f["width_m"]),
                    float(f["yaw"]),
                    str(f["kind"]),
                    str(f["name"]),
                )
                for f in d["fixtures"]
            ),
        )
