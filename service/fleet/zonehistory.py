"""The fab's obstacle model learned from the history: built from the completed missions at
start, moved by every mission that completes since.

What a completed mission teaches: the metres its route (start and waypoints) ran in each
zone (`ZoneGrid.lengths`), and the obstacles it met (its `obstacle_detected` events with
the robot's place, robots aside), each with the action the navigator took and, for a wait,
how long the way stayed blocked (`blocking_of_wait`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from service.schemas.forecast import ObstacleModelPublic, PriorPublic, ZonePublic
from service.store.records import CompletedRoute, EventRecord
from sim.causes import Cause
from sim.fabmap import FabMap
from sim.obstacle_model import (
    ENOUGH_WEIGHT,
    PAPER_PRIOR,
    ObstacleModel,
    Prior,
    Sighting,
    ZoneModel,
    blocking_of_wait,
)
from sim.zones import ZoneGrid

OBSTACLE_EVENTS = frozenset({"obstacle_detected", "obstacle_action", "obstacle_cleared"})


@dataclass(slots=True)
class _Open:
    """An obstacle seen and not yet cleared."""

    t_s: float | None
    x: float
    y: float
    counted: bool  # not a robot, and placed
    action: str | None = None
    stopped: bool = False


def _number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _is_robot(cause: object) -> bool:
    met = Cause.parse(cause) if isinstance(cause, str) else None
    return met is not None and met.kind == "robot"


def sightings_of(events: Iterable[EventRecord]) -> list[Sighting]:
    """The obstacles a mission's events tell of, in order. An obstacle without a place (an
    event stored before the robot's place was in it) or met as a robot is left out; one
    never cleared (the mission ended first) counts, with no blocking time."""
    out: list[Sighting] = []
    current: _Open | None = None

    def close(o: _Open, cleared_s: float | None, action: str | None) -> None:
        if not o.counted:
            return
        done = o.action or action or "wait"
        blocked = None
        if done == "wait" and cleared_s is not None and o.t_s is not None:
            blocked = blocking_of_wait(o.t_s, cleared_s, o.stopped)
        out.append(Sighting(o.x, o.y, done, blocked))

    for e in events:
        if e.kind == "obstacle_detected":
            if current is not None:
                close(current, None, None)
            x, y = _number(e.data.get("x")), _number(e.data.get("y"))
            robot = _is_robot(e.data.get("cause"))  # traffic, not one of the fab's obstacles
            current = _Open(
                e.t_s, x or 0.0, y or 0.0, counted=x is not None and y is not None and not robot
            )
        elif current is None:
            continue
        elif e.kind == "obstacle_action":
            action = e.data.get("action")
            if isinstance(action, str):
                current.action = action
                current.stopped = current.stopped or action == "wait"
        elif e.kind == "obstacle_cleared":
            given = e.data.get("action")
            close(current, e.t_s, given if isinstance(given, str) else None)
            current = None
    if current is not None:
        close(current, None, None)
    return out


def _round(value: float, digits: int = 6) -> float:
    return float(f"{value:.{digits}g}")


class ZoneHistory:
    """The obstacle model of one map, and the history it was learned from, kept per zone
    (metres, obstacles, blocking times): a completed mission rebuilds only the zones it
    touched, the model and GET /history/obstacles alike."""

    def __init__(self, fab_map: FabMap, prior: Prior = PAPER_PRIOR) -> None:
        self.map_name = str(getattr(fab_map, "name", ""))
        self.grid = ZoneGrid.of_map(fab_map)
        self.prior = prior
        self.missions = 0  # completed missions learned from
        self._metres: dict[str, float] = {}
        self._obstacles: dict[str, int] = {}
        self._blockings: dict[str, list[float]] = {}
        self._models: dict[str, ZoneModel] = {}  # the zones with history
        self._dirty: set[str] = set()  # zones whose model is due to be built again
        self.model = ObstacleModel(self.grid, prior)
        self.version = 0  # grows with every change of the model
        self._shown: dict[str, ZonePublic] = {}
        self._shown_dirty: set[str] = {z.id for z in self.grid.zones()}
        self._public: tuple[int, ObstacleModelPublic] | None = None
        self._prior_quantiles: list[float] | None = None

    def add(self, route: CompletedRoute) -> None:
        """Count one completed mission in (the model moves at the next `relearn`)."""
        for zone, metres in self.grid.lengths(route.points).items():
            if metres > 0:
                self._metres[zone] = self._metres.get(zone, 0.0) + metres
                self._dirty.add(zone)
        for s in sightings_of(route.events):
            zone = self.grid.zone_at(s.x, s.y)
            self._obstacles[zone] = self._obstacles.get(zone, 0) + 1
            if s.blocked_s is not None and math.isfinite(s.blocked_s) and s.blocked_s >= 0:
                self._blockings.setdefault(zone, []).append(s.blocked_s)
            self._dirty.add(zone)
        self.missions += 1

    def relearn(self) -> None:
        """The model with the zones counted in since the last time (the same as
        `ObstacleModel.learn` over the whole history, zone by zone)."""
        if not self._dirty:
            return
        for zone in self._dirty:
            self._models[zone] = ZoneModel(
                self.grid.zone(zone),
                self.prior,
                self._metres.get(zone, 0.0),
                self._obstacles.get(zone, 0),
                tuple(self._blockings.get(zone, ())),
            )
        self._shown_dirty |= self._dirty
        self._dirty = set()
        # A new model, never one changed in place: a forecast reads one whole model.
        self.model = ObstacleModel.of_zones(self.grid, self.prior, self._models.values())
        self.version += 1

    def learn(self, routes: Iterable[CompletedRoute]) -> None:
        for route in routes:
            self.add(route)
        self.relearn()

    def public(self, with_history: bool = False) -> ObstacleModelPublic:
        """GET /history/obstacles: every zone row by row (with_history: only those with any)."""
        if self._public is None or self._public[0] != self.version:
            self._public = (self.version, self._build())
        shown = self._public[1]
        if not with_history:
            return shown
        return shown.model_copy(update={"zones": [z for z in shown.zones if z.id in self._models]})

    def _build(self) -> ObstacleModelPublic:
        for zone in self._shown_dirty:
            self._shown[zone] = self._zone(self.model.of(zone))
        self._shown_dirty = set()
        p = self.prior
        return ObstacleModelPublic(
            map=self.map_name,
            zone_m=self.grid.size_m,
            prior=PriorPublic(
                rate_per_m=_round(p.rate_per_m),
                metres=p.metres,
                blocking_median_s=round(p.blocking_median_s, 3),
                blocking_sigma=round(p.blocking_sigma, 4),
                weight=p.weight,
            ),
            enough_weight=ENOUGH_WEIGHT,
            zones=[self._shown[z.id] for z in self.grid.zones()],
        )

    def _zone(self, z: ZoneModel) -> ZonePublic:
        if z.blockings:
            p50, p90 = z.blocking_quantiles((0.5, 0.9))
        else:  # the prior's, the same in every zone without a wait seen
            if self._prior_quantiles is None:
                self._prior_quantiles = z.blocking_quantiles((0.5, 0.9))
            p50, p90 = self._prior_quantiles
        zone = z.zone
        return ZonePublic(
            id=zone.id,
            x0=round(zone.x0, 3),
            y0=round(zone.y0, 3),
            x1=round(zone.x1, 3),
            y1=round(zone.y1, 3),
            metres=round(z.metres, 2),
            obstacles=z.obstacles,
            waits=len(z.blockings),
            rate_per_m=_round(z.rate_per_m),
            blocking_p50_s=round(p50, 2),
            blocking_p90_s=round(p90, 2),
            history_weight=round(min(z.rate_weight, z.blocking_weight), 4),
            enough=z.enough,
        )
