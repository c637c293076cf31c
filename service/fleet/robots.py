"""The fleet's robots: add, remove, reset, where they are, and how the API shows them."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Protocol

from service.clock import Clock, iso_from_unix
from service.errors import Conflict, FieldError, Invalid, NotFound, field_error
from service.fleet.onmap import ROBOT_CLEARANCE_M, off_floor_error, robot_in_the_way
from service.fleet.state import MissionState, RobotState
from service.fleet.views import robot_public
from service.schemas import RobotPublic
from service.schemas.robots import VehiclePublic
from service.store import robots as robots_db
from service.store.records import RobotRecord
from service.store.writer import Store
from service.vda5050.ids import VehicleId
from service.workers.backend import WorkerBackend
from sim.types import Pose

if TYPE_CHECKING:
    from sim.fabmap import FabMap

log = logging.getLogger(__name__)


class Vehicles(Protocol):
    """The VDA 5050 vehicles among the robots (`service.vda5050.bridge.VdaBridge`)."""

    def claim(self, robot_id: str, vehicle: VehicleId) -> None:
        """Make `robot_id` that vehicle when the backend adds it; Conflict if another
        robot is that vehicle."""
        ...

    def public(self, robot_id: str) -> VehiclePublic | None: ...


class Robots:
    """The registry of robots, and the one place their poses are checked on the map."""

    def __init__(
        self,
        clock: Clock,
        store: Store,
        backend: WorkerBackend,
        fab_map: FabMap,
        missions: dict[str, MissionState],
        vehicles: Vehicles | None = None,
    ) -> None:
        self.clock = clock
        self.vehicles = vehicles
        self.store = store
        self.backend = backend
        self.fab_map = fab_map
        self._missions = missions  # queued and running, by id (the mission book's)
        self.by_id: dict[str, RobotState] = {}
        self.changes = 0  # robots placed, removed or reset: what a snapshot shows changed

    def get(self, robot_id: str) -> RobotState:
        r = self.by_id.get(robot_id)
        if r is None:
            raise NotFound(f"There is no robot {robot_id!r}.")
        return r

    def running(self, r: RobotState) -> MissionState | None:
        """The mission the robot runs (started, and the robot said so)."""
        m = self._missions.get(r.mission_id) if r.mission_id is not None else None
        return m if m is not None and not m.starting else None

    def public(self, r: RobotState) -> RobotPublic:
        vehicle = self.vehicles.public(r.id) if self.vehicles is not None else None
        return robot_public(r, self.running(r) is not None, vehicle)

    def place(self, record: RobotRecord) -> RobotState | None:
        """Put a robot on a worker (a new one, or one restored from the history), or follow
        its vehicle; None for a vehicle when the service has no MQTT broker."""
        if record.vehicle is not None:
            if self.vehicles is None:
                log.error(
                    "Robot %r is the VDA 5050 vehicle %s, and this service has no MQTT "
                    "broker: start it with --mqtt-url to supervise it.",
                    record.id,
                    record.vehicle,
                )
                return None
            self.vehicles.claim(record.id, record.vehicle)
        index = self.backend.add_robot(record.id, record.pose)
        r = RobotState(record.id, index, record.pose, record.created_at)
        self.by_id[record.id] = r
        self.changes += 1
        return r

    async def add(self, robot_id: str, pose: Pose, vehicle: VehicleId | None = None) -> RobotState:
        if robot_id in self.by_id:
            raise Conflict(f"Robot {robot_id!r} already exists.")
        if vehicle is not None and self.vehicles is None:
            raise Invalid(
                [
                    field_error(
                        ("body", "source"),
                        "This service has no MQTT broker for VDA 5050 vehicles: start it with "
                        "--mqtt-url mqtt://HOST:PORT, or add a simulated robot (source sim).",
                        "vda5050",
                    )
                ]
            )
        problems = self.pose_problems(("body", "pose"), pose)
        if problems:
            raise Invalid(problems)
        other = robot_in_the_way(self.by_id.values(), pose)
        if other is not None:
            raise Conflict(
                f"Robot {other.id!r} is at ({other.pose.x:.2f}, {other.pose.y:.2f}), within "
                f"{ROBOT_CLEARANCE_M:.2f} m of ({pose.x:g}, {pose.y:g}): put robot "
                f"{robot_id!r} somewhere else, or remove {other.id!r} first."
            )
        record = RobotRecord(robot_id, pose, iso_from_unix(self.clock.unix_now()), vehicle)
        r = self.place(record)
        assert r is not None  # a vehicle without a broker was refused above
        await self.store.call(lambda conn: robots_db.upsert(conn, record))
        return r

    async def remove(self, robot_id: str) -> None:
        r = self.get(robot_id)
        if r.mission_id is not None or r.queue:
            busy = r.mission_id or r.queue[0]
            raise Conflict(
                f"Robot {robot_id!r} has mission {busy!r} running or queued: cancel its "
                "missions before removing it."
            )
        del self.by_id[robot_id]
        self.changes += 1
        self.backend.remove_robot(robot_id)
        now = iso_from_unix(self.clock.unix_now())
        await self.store.call(lambda conn: robots_db.mark_removed(conn, robot_id, now))

    def reset(self, robot_id: str, pose: Pose) -> None:
        """Put an idle robot back at `pose` (the demo does this between runs)."""
        r = self.get(robot_id)
        if r.mission_id is not None:
            raise Conflict(f"Robot {robot_id!r} is running a mission.")
        r.pose = pose
        r.tel = None
        self.changes += 1
        r.ckpt = None
        self.backend.reset_robot(robot_id, pose)

    def pose_problems(self, loc: tuple[str | int, ...], pose: Pose) -> list[FieldError]:
        given = {"x": pose.x, "y": pose.y, "theta": pose.theta}
        off = off_floor_error(self.fab_map, loc, pose.x, pose.y, given)
        return [off] if off is not None else []
