"""The shared world's obstacles: the registry, its tombstones and expiry, and placement."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

from service.clock import Clock
from service.errors import Invalid, NotFound
from service.fleet.onmap import nearest_rect, off_floor_error
from service.fleet.publish import Publisher
from service.fleet.state import MissionState, RobotState
from service.messages import ObstacleMsg
from service.schemas import ObstacleCreate, ObstaclePublic
from service.util import new_id
from service.workers.backend import WorkerBackend
from service.workers.protocol import ObstaclesChanged
from sim.params import RobotParams
from sim.placement import ahead_of_robot
from sim.types import Obstacle, Rect

if TYPE_CHECKING:
    from sim.fabmap import FabMap

MAX_TOMBSTONES = 10_000  # removed obstacle ids the workers are told never to resurrect
MET_WITHIN_M = 0.5  # [m] a detected hit this near an obstacle's outline is that obstacle
RETIRED_KEEP_S = 600.0  # [s] world time an expired obstacle is still sent to workers


@dataclass(frozen=True, slots=True)
class _Meta:
    robot_id: str | None  # the robot it was dropped ahead of, or that spawned it
    appeared_at: str


class Obstacles:
    def __init__(
        self,
        clock: Clock,
        backend: WorkerBackend,
        publish: Publisher,
        robot: RobotParams,
        fab_map: FabMap,
    ) -> None:
        self.clock = clock
        self.fab_map = fab_map
        self.backend = backend
        self.publish = publish
        self.robot = robot  # the chassis, for "ahead of the robot"
        self.live: dict[str, Obstacle] = {}
        self._meta: dict[str, _Meta] = {}
        self.tombstones: deque[str] = deque(maxlen=MAX_TOMBSTONES)  # removed by an operator
        # Obstacles whose lifetime has passed on the world clock: gone from the API, but
        # still sent to a restarted worker for a while, for robots whose clocks lag the
        # world's (and for a restart that replays steps past a checkpoint).
        self.retired: dict[str, Obstacle] = {}

    def public(self, o: Obstacle) -> ObstaclePublic:
        meta = self._meta.get(o.id)
        return ObstaclePublic(
            id=o.id,
            x=o.rect.cx,
            y=o.rect.cy,
            yaw=o.rect.yaw,
            width_m=o.rect.width_m,
            depth_m=o.rect.length_m,
            lifetime_s=o.lifetime_s,
            appeared_at=meta.appeared_at if meta else self.clock.iso(o.appeared_s),
            robot_id=meta.robot_id if meta else None,
        )

    def all_public(self) -> list[ObstaclePublic]:
        return [self.public(o) for o in self.live.values()]

    def create(
        self, body: ObstacleCreate, robot: RobotState | None, mission: MissionState | None
    ) -> ObstaclePublic:
        """An obstacle from the API: at a point, or ahead of `robot` on its route."""
        if robot is not None:
            assert body.ahead_m is not None
            cx, cy, yaw = self.ahead_of(robot, mission, body.ahead_m, body.depth_m, body.offset_m)
            outside = off_floor_error(self.fab_map, ("body", "ahead_m"), cx, cy, body.ahead_m)
        else:
            assert body.x is not None and body.y is not None
            cx, cy, yaw = body.x, body.y, body.yaw
            outside = off_floor_error(self.fab_map, ("body",), cx, cy, {"x": cx, "y": cy})
        if outside is not None:
            raise Invalid([outside])
        o = Obstacle(
            id=new_id("o"),
            rect=Rect(cx, cy, body.depth_m, body.width_m, yaw, kind="obstacle", name="api"),
            appeared_s=self.clock.now(),
            lifetime_s=body.lifetime_s,
        )
        self.add(o, body.robot_id)
        return self.public(o)

    def ahead_of(
        self,
        r: RobotState,
        mission: MissionState | None,
        ahead_m: float,
        depth_m: float,
        offset_m: float,
    ) -> tuple[float, float, float]:
        """Where the sim places a disturbance `ahead_m` ahead of this robot: on its route
        when it runs a mission (into the next legs past the current one's end), along its
        heading when idle."""
        p = r.pose
        leg = r.tel.leg if r.tel is not None else None
        if mission is None or leg is None:
            return ahead_of_robot(
                self.robot, p.x, p.y, p.theta, (), None, ahead_m, depth_m, offset_m
            )
        return ahead_of_robot(
            self.robot, p.x, p.y, p.theta, mission.plan.legs, leg - 1, ahead_m, depth_m, offset_m
        )

    def met_at(self, mission_id: str | None, x: float, y: float) -> str | None:
        """The id of the obstacle that a robot on `mission_id` saw at (x, y): the nearest
        one it can meet, within a laser beam gap of the point; None if none is."""
        seen = (
            (o.id, o.rect)
            for o in [*self.live.values(), *self.retired.values()]
            if o.seen_by(mission_id)
        )
        return nearest_rect(seen, x, y, MET_WITHIN_M)

    def add(self, o: Obstacle, robot_id: str | None) -> None:
        """A new obstacle: from the API, or spawned by a mission's script."""
        if o.id in self.live or o.id in self.tombstones or o.id in self.retired:
            return
        self.live[o.id] = o
        self._meta[o.id] = _Meta(robot_id, self.clock.iso(o.appeared_s))
        self.backend.change_obstacles(ObstaclesChanged(added=(o,)))
        self.publish.telemetry(ObstacleMsg(event="added", obstacle=self.public(o)))

    def remove(self, obstacle_id: str) -> None:
        """An operator moved it away: no robot meets it again."""
        o = self.live.get(obstacle_id)
        if o is None:
            raise NotFound(f"There is no obstacle {obstacle_id!r}.")
        public = self.public(o)
        del self.live[obstacle_id]
        self._meta.pop(obstacle_id, None)
        self.tombstones.append(obstacle_id)
        self.backend.change_obstacles(ObstaclesChanged(removed=(obstacle_id,)))
        self.publish.telemetry(ObstacleMsg(event="removed", obstacle=public))

    def expire(self) -> None:
        """Obstacles whose lifetime has passed leave the API (each worker forgets them once
        they are past for all of its robots)."""
        now = self.clock.now()
        for o in list(self.live.values()):
            if o.lifetime_s is not None and now >= o.appeared_s + o.lifetime_s:
                public = self.public(o)
                del self.live[o.id]
                self._meta.pop(o.id, None)
                self.retired[o.id] = o
                self.publish.telemetry(ObstacleMsg(event="removed", obstacle=public))
        for oid, o in list(self.retired.items()):
            if o.lifetime_s is not None and now >= o.appeared_s + o.lifetime_s + RETIRED_KEEP_S:
                del self.retired[oid]

    def whole_state(self) -> ObstaclesChanged:
        """Every obstacle and tombstone, for a worker that knows nothing yet."""
        return ObstaclesChanged(
            added=(*self.live.values(), *self.retired.values()), removed=tuple(self.tombstones)
        )
