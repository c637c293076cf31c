"""The fab's obstacle model learned from the history: moved by every mission that
completes, its sums kept in the history as they grow (`service.store.learned`) and read at
start, with the completed missions not in them yet (`restore_zones`).

What a completed mission teaches, zone by zone (`docs/forecast.md`):
- **the obstacles it met**, one by one: every obstacle its lasers saw in the way (the
  `seen` of an `obstacle_cleared` event, the one detected included), counted once per
  mission, at the robot's place when it detected the first of them (`obstacle_detected`'s
  x, y); robots are traffic, not obstacles. A wait also tells the blocking time
  (`blocking_of_wait`), one per wait, and a bypass a bound below it (the obstacle was
  still there when the robot turned aside: `sim.blocking`);
- **its exposure**, the metres where it could have met one: its route's metres in each zone
  (`ZoneGrid.lengths`), less the last `TAIL_M` of the route (one stepping in `AHEAD_M`
  ahead there would stand past the last waypoint: neither the robot nor the forecast meets
  it), and less `HIDDEN_SHARE` of the stretch a robot travelled between detecting an
  obstacle and stopping before it to wait: one stepping in there stands behind the one
  waited for and is seen only if it outstays it, which for two blocking times drawn alike
  is one time in two (one that left unseen is not evidence of a quiet zone).
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from service.schemas.forecast import ObstacleModelPublic, PriorPublic, ZonePublic
from service.store import learned
from service.store.learned import Lesson, ZoneSums
from service.store.records import CompletedRoute, EventRecord
from service.store.writer import Store
from sim.causes import Cause
from sim.fabmap import FabMap
from sim.forecast import AHEAD_M
from sim.obstacle_model import (
    ENOUGH_WEIGHT,
    PAPER_PRIOR,
    QUANTILE_DRAWS,
    History,
    ObstacleModel,
    Prior,
    Sighting,
    ZoneModel,
    blocking_of_wait,
)
from sim.obstacle_pooling import RateHyper
from sim.params import NavParams
from sim.zones import ZoneGrid

TAIL_M = AHEAD_M - NavParams().protection_m
"""[m] the end of a route where nothing can be met: an obstacle stepping in `AHEAD_M`
ahead of the robot there stands beyond the robot's stop at the last waypoint."""
REFIT_GROWTH = 0.01
"""The rates' level (μ, β, τ) is fitted again once the exposure or the obstacles counted
have grown by this share since it was last fitted (a fit costs about 15 ms on the paper
map; each zone's posterior is built again at every completed mission)."""
HIDDEN_SHARE = 0.5
"""The share of the stretch from an obstacle's detection to the stop before it that does
not count as exposure when the robot then waits (one stepping in there is seen only if it
outstays the one waited for: one time in two for two blocking times drawn alike)."""

log = logging.getLogger(__name__)
OBSTACLE_EVENTS = frozenset({"obstacle_detected", "obstacle_action", "obstacle_cleared"})


@dataclass(slots=True)
class _Open:
    """An obstacle seen and not yet cleared."""

    t_s: float | None
    x: float
    y: float
    counted: bool  # not a robot, and placed
    placed: bool = True
    action: str | None = None
    stopped: bool = False
    action_t_s: float | None = None  # [s] when the robot, at rest, decided what to do
    seen: set[str] = field(default_factory=set)  # "obstacle:<id>"
    stop_in_m: float = 0.0  # [m] from the robot's place to its stop


def _number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _is_robot(cause: object) -> bool:
    met = Cause.parse(cause) if isinstance(cause, str) else None
    return met is not None and met.kind == "robot"


def _is_obstacle(cause: str) -> bool:
    met = Cause.parse(cause)
    return met is not None and met.kind == "obstacle"


def sightings_of(events: Iterable[EventRecord]) -> list[Sighting]:
    """The obstacles a mission's events tell of, one by one, in order: each obstacle the
    lasers saw in the way of an encounter (its `obstacle_cleared`'s `seen`, the one
    detected included; an event without `seen` counts one), each once in the mission, at
    the place of the encounter. The first of an encounter carries its action and, for a
    wait, the blocking time (for a bypass, how long it was known to stay: until the robot
    turned aside); the others the action only. An encounter without a place (an
    event stored before the robot's place was in it) or met as a robot is left out; one
    never cleared (the mission ended first) counts, with no blocking time."""
    out: list[Sighting] = []
    counted: set[str] = set()
    for o, cleared_s, action in _encounters(events):
        if not o.counted:
            continue
        done = o.action or action or "wait"
        blocked = longer = None
        if done == "wait" and cleared_s is not None and o.t_s is not None:
            blocked = blocking_of_wait(o.t_s, cleared_s, o.stopped)
        elif done != "wait" and o.action_t_s is not None and o.t_s is not None:
            longer = max(0.0, o.action_t_s - o.t_s)  # still there when the robot turned aside
        fresh = sorted(o.seen - counted)
        if o.seen and not fresh:
            continue  # all of them were counted in an encounter before
        counted |= o.seen
        out.append(Sighting(o.x, o.y, done, blocked, longer))
        out.extend(Sighting(o.x, o.y, done, None) for _ in fresh[1:])
    return out


def exposure_of(route: CompletedRoute, grid: ZoneGrid) -> dict[str, float]:
    """[m] per zone: where the mission could have met an obstacle (the module's rules)."""
    points = list(route.points)
    out = grid.lengths(points)
    if len(points) >= 2:
        (ax, ay), (bx, by) = points[-2], points[-1]
        last = math.hypot(bx - ax, by - ay)
        if last > 0:
            u = max(0.0, 1.0 - TAIL_M / last)
            tail = grid.segment_lengths(ax + (bx - ax) * u, ay + (by - ay) * u, bx, by)
            for zone, metres in tail:
                out[zone] = out.get(zone, 0.0) - metres
    for o, _, _ in _encounters(route.events):
        if o.stopped and o.placed:
            zone = grid.zone_at(o.x, o.y)
            out[zone] = out.get(zone, 0.0) - HIDDEN_SHARE * o.stop_in_m
    return {z: max(m, 0.0) for z, m in out.items() if m > 1e-9}


def _encounters(events: Iterable[EventRecord]) -> list[tuple[_Open, float | None, str | None]]:
    """Each obstacle encounter of a mission's events: what was seen, when it was cleared
    (None: never) and the action the clearing gave."""
    out: list[tuple[_Open, float | None, str | None]] = []
    current: _Open | None = None
    for e in events:
        if e.kind == "obstacle_detected":
            if current is not None:
                out.append((current, None, None))
            x, y = _number(e.data.get("x")), _number(e.data.get("y"))
            cause = e.data.get("cause")
            robot = _is_robot(cause)  # traffic, not one of the fab's obstacles
            placed = x is not None and y is not None
            current = _Open(e.t_s, x or 0.0, y or 0.0, counted=placed and not robot)
            current.placed = placed
            current.stop_in_m = max(_number(e.data.get("stop_in_m")) or 0.0, 0.0)
            if not robot and isinstance(cause, str) and _is_obstacle(cause):
                current.seen.add(cause)
        elif current is None:
            continue
        elif e.kind == "obstacle_action":
            action = e.data.get("action")
            if isinstance(action, str):
                current.action = action
                current.stopped = current.stopped or action == "wait"
                current.action_t_s = e.t_s
        elif e.kind == "obstacle_cleared":
            seen = e.data.get("seen")
            if isinstance(seen, list) and not _is_robot(e.data.get("cause")):
                current.seen |= {c for c in seen if isinstance(c, str) and _is_obstacle(c)}
            given = e.data.get("action")
            out.append((current, e.t_s, given if isinstance(given, str) else None))
            current = None
    if current is not None:
        out.append((current, None, None))
    return out


def _round(value: float, digits: int = 6) -> float:
    return float(f"{value:.{digits}g}")


LEARNING_RULES = 1
"""The version of what a mission teaches (`exposure_of`, `sightings_of`): part of the
stored state's key, so a change of these rules has the history learned again."""


class ZoneHistory:
    """The obstacle model of one map, and the history it was learned from, kept per zone
    (exposure, obstacles, blocking times: `ZoneSums`). The population level is fitted to
    every zone, so a completed mission moves every zone's model a little: `relearn` builds
    it again from the per-zone sums (the same as `ObstacleModel.learn` over the whole
    history, but for the rates' level, fitted again only once the history grew by
    `REFIT_GROWTH`). The sums are exact and the blocking times sorted: the model depends on
    the missions learned, not on their order."""

    def __init__(self, fab_map: FabMap, prior: Prior = PAPER_PRIOR) -> None:
        self.map_name = str(getattr(fab_map, "name", ""))
        self.grid = ZoneGrid.of_map(fab_map)
        self.prior = prior  # the anchor
        self._sums = ZoneSums()
        self._dirty = False  # the model is due to be built again
        self._rates: RateHyper | None = None  # the rates' level, and the sums it was fitted to
        self._fitted_to = (0.0, 0)
        self.model = ObstacleModel(self.grid, prior)
        self.version = 0  # grows with every change of the model
        self._public: tuple[int, ObstacleModelPublic] | None = None

    @property
    def missions(self) -> int:
        """Completed missions learned from."""
        return self._sums.missions

    @property
    def key(self) -> str:
        """What the stored sums must have been learned under to be this model's: the rules
        and the zone grid."""
        g = self.grid
        return (
            f"rules {LEARNING_RULES}, tail {TAIL_M!r} m, hidden {HIDDEN_SHARE!r}; "
            f"zones of {g.size_m!r} m over ({g.xmin!r}, {g.ymin!r}, {g.xmax!r}, {g.ymax!r})"
        )

    def restore(self, sums: ZoneSums) -> None:
        """Take the sums of a history learned before (`service.store.learned`) as this
        model's own (the model moves at the next `relearn`)."""
        self._sums = sums
        self._dirty = True

    def lesson_of(self, route: CompletedRoute) -> Lesson:
        """What one completed mission teaches, zone by zone (the module's rules)."""
        metres = exposure_of(route, self.grid)
        obstacles: dict[str, int] = {}
        blockings, longer = [], []
        for s in sightings_of(route.events):
            zone = self.grid.zone_at(s.x, s.y)
            obstacles[zone] = obstacles.get(zone, 0) + 1
            if s.blocked_s is not None and math.isfinite(s.blocked_s) and s.blocked_s >= 0:
                blockings.append((zone, s.blocked_s))
            elif s.longer_s is not None and math.isfinite(s.longer_s) and s.longer_s >= 0:
                longer.append((zone, s.longer_s))
        return Lesson(
            route.mission_id,
            tuple((z, m) for z, m in metres.items() if math.isfinite(m)),
            tuple(obstacles.items()),
            tuple(blockings),
            tuple(longer),
        )

    def add(self, route: CompletedRoute) -> Lesson:
        """Count one completed mission in (the model moves at the next `relearn`); what it
        taught, for the store to keep."""
        lesson = self.lesson_of(route)
        self._sums.take(lesson)
        self._dirty = True
        return lesson

    def relearn(self) -> None:
        """The model with the missions counted in since the last time."""
        if not self._dirty:
            return
        self._dirty = False
        sums = self._sums
        history = History(
            sums.exposure(),
            {z: sums.obstacles[z] for z in sorted(sums.obstacles)},
            {z: tuple(sums.blockings[z]) for z in sorted(sums.blockings)},
            {z: tuple(sums.longer[z]) for z in sorted(sums.longer)},
        )
        total = (math.fsum(history.metres.values()), sum(history.obstacles.values()))
        was_m, was_n = self._fitted_to
        if self._rates is not None and (
            total[0] > was_m * (1 + REFIT_GROWTH) or total[1] > was_n * (1 + REFIT_GROWTH)
        ):
            self._rates = None  # the history grew enough to move the rates' level: fit it again
        # A new model, never one changed in place: a forecast reads one whole model.
        self.model = ObstacleModel.of_history(self.grid, history, self.prior, self._rates)
        if self._rates is None:
            self._rates, self._fitted_to = RateHyper.of(self.model.prior), total
        self.version += 1

    def learn(self, routes: Iterable[CompletedRoute]) -> list[Lesson]:
        """Count every one of `routes` in and build the model; what each taught."""
        lessons = [self.add(route) for route in routes]
        self.relearn()
        return lessons

    def public(self, with_history: bool = False) -> ObstacleModelPublic:
        """GET /history/obstacles: every zone row by row (with_history: only those with any)."""
        if self._public is None or self._public[0] != self.version:
            self._public = (self.version, self._build())
        shown = self._public[1]
        if not with_history:
            return shown
        known = {z.zone.id for z in self.model.with_history()}
        return shown.model_copy(update={"zones": [z for z in shown.zones if z.id in known]})

    def _build(self) -> ObstacleModelPublic:
        p = self.model.prior
        draws = p.draw_blocking(np.random.default_rng(0), QUANTILE_DRAWS)
        prior_q = [float(v) for v in np.quantile(draws, (0.5, 0.9))]
        logs = np.log(np.maximum(draws, 1e-3))
        return ObstacleModelPublic(
            map=self.map_name,
            zone_m=self.grid.size_m,
            prior=PriorPublic(
                rate_per_m=_round(p.rate_per_m),
                metres=_round(p.metres),
                neighbour_metres=_round(p.neighbour_m) if math.isfinite(p.neighbour_m) else None,
                blocking_median_s=round(prior_q[0], 3),
                blocking_sigma=round(float(logs.std()), 4),
                weight=_round(p.weight),
            ),
            enough_weight=ENOUGH_WEIGHT,
            zones=[self._zone(z, prior_q) for z in self.model.all()],
        )

    def _zone(self, z: ZoneModel, prior_q: Sequence[float]) -> ZonePublic:
        # a zone without a wait seen has the fab's blocking time, the same in every one
        p50, p90 = z.blocking_quantiles((0.5, 0.9)) if z.blockings else prior_q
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


def restore_zones(zones: ZoneHistory, store: Store, page: int = 5000) -> None:
    """At start (off the event loop): the model from the sums the history keeps
    (`service.store.learned`), and the completed missions not in them yet learned and
    recorded, `page` at a time (after an upgrade, the whole history once; a stored state of
    another map or other rules is learned again from the history kept)."""
    t0 = time.perf_counter()
    key = zones.key

    def stored(conn: learned.Conn) -> ZoneSums | None:
        sums = learned.load(conn, key)
        if sums is None:
            learned.reset(conn, key)
        return sums

    sums = store.call_blocking(stored)
    if sums is not None:
        zones.restore(sums)
    after, added = 0, 0
    while True:
        found = store.call_blocking(
            functools.partial(learned.unlearned, after_seq=after, limit=page)
        )
        if found.last_seq is None:
            break
        lessons = [zones.add(route) for route in found.routes]
        store.submit(
            functools.partial(learned.record, lessons=lessons, unreadable=found.unreadable)
        )
        after, added = found.last_seq, added + len(lessons)
    store.submit(learned.compact)  # the times recorded since the last start, packed
    zones.relearn()
    if added or sums is None:
        log.info(
            "The obstacle model learned %d completed missions not in its stored state in "
            "%.1f s (%d in all).",
            added,
            time.perf_counter() - t0,
            zones.missions,
        )
