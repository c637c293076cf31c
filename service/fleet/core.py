"""The fleet's one face to the API, the lifespan and the workers: it composes the parts.

Everything here runs on the event loop. Workers send records (`service.workers.protocol`)
through the backend; `Ingest` turns them into live state, stream messages, alerts and
history rows.
"""

from __future__ import annotations

import asyncio
import logging
import re
from collections.abc import Sequence
from datetime import datetime
from typing import TYPE_CHECKING

from service.alerts import AlertEngine
from service.clock import Clock
from service.errors import Invalid, field_error
from service.fleet import reports
from service.fleet.forecasts import ChainRunner
from service.fleet.historyreads import HistoryReader
from service.fleet.holdups import Holdups
from service.fleet.ingest import Ingest
from service.fleet.missions import MissionBook
from service.fleet.obstacles import Obstacles
from service.fleet.publish import Publisher
from service.fleet.recovery import Recovery
from service.fleet.retention import Retention
from service.fleet.robots import Robots, Vehicles
from service.fleet.state import MissionState, RobotState
from service.fleet.stuck import StuckWatch
from service.fleet.traffic import FleetTraffic
from service.fleet.zonehistory import ZoneHistory, restore_zones
from service.hub import Hub
from service.messages import AlertMsg, SnapshotMsg, TelemetryMessage
from service.metrics import Metrics
from service.schemas import (
    CURSOR_PATTERN,
    Health,
    MissionCreate,
    MissionCreated,
    MissionDetail,
    MissionPage,
    MissionPublic,
    MissionWhatIf,
    ObstacleCreate,
    ObstacleModelPublic,
    ObstaclePublic,
    RobotPublic,
)
from service.settings import Settings
from service.store import robots as robots_db
from service.store.records import RobotRecord
from service.store.writer import Store
from service.vda5050.ids import VehicleId
from service.workers.backend import WorkerBackend, WorkerRestart
from service.workers.protocol import Record, RobotStateRec
from sim.params import RobotParams
from sim.types import Pose

if TYPE_CHECKING:
    from service.store.db import Connection
    from sim.fabmap import FabMap

log = logging.getLogger(__name__)


class Fleet:
    """The live state of robots, missions and obstacles, and what changes it."""

    def __init__(
        self,
        settings: Settings,
        clock: Clock,
        store: Store,
        hub: Hub,
        fab_map: FabMap,
        backend: WorkerBackend,
        metrics: Metrics | None = None,
        forecast_pool: ChainRunner | None = None,
        vehicles: Vehicles | None = None,
    ) -> None:
        """`forecast_pool`: where the schedule forecasts run (None: on the event loop);
        `vehicles`: the VDA 5050 vehicles among the robots (None: no MQTT broker)."""
        self.settings = settings
        self.metrics = metrics if metrics is not None else Metrics()
        self.clock = clock
        self.store = store
        self.hub = hub
        self.fab_map = fab_map
        self.backend = backend
        self.alerts = AlertEngine(enter_s=0.0, recover_s=settings.margin_recover_s)
        publish = self._publish = Publisher(hub, store, settings.alert_webhooks)
        live: dict[str, MissionState] = {}
        self._robots = Robots(clock, store, backend, fab_map, live, vehicles)
        self.zones = ZoneHistory(fab_map)
        self.missions = MissionBook(
            clock,
            store,
            backend,
            publish,
            self.alerts,
            self._robots,
            fab_map,
            live,
            self.zones,
            settings.forecast_samples,
            self.metrics,
            forecast_pool,
        )
        self.obstacles = Obstacles(clock, backend, publish, RobotParams(), fab_map)
        self.ingest = Ingest(
            clock,
            store,
            publish,
            self.alerts,
            self._robots,
            self.missions,
            self.obstacles,
            self.metrics,
        )
        self.traffic = FleetTraffic(clock, backend, publish, fab_map, settings.traffic_decider)
        self.holdups = Holdups(
            clock,
            self._robots,
            self.obstacles,
            self.traffic,
            StuckWatch(settings.stuck_after_s),
            self.metrics,
        )
        self.retention = Retention(clock, store, settings)
        self.history = HistoryReader(store, settings.alert_webhooks, self.missions.reader)
        self.recovery = Recovery(
            backend, publish, self.alerts, self._robots, self.missions, self.obstacles, self.ingest
        )

    @property
    def robots(self) -> dict[str, RobotState]:
        return self._robots.by_id

    @property
    def state_version(self) -> int:
        """Grows with every change a snapshot shows that a pose message does not carry (a
        robot added, removed or reset; any telemetry message but a pose)."""
        return self._publish.changes + self._robots.changes

    # --- lifecycle -----------------------------------------------------------------

    def load(self) -> None:
        """Restore robots and idempotency keys from the database; end lost missions; the
        obstacle model from what it had learned (`restore_zones`)."""

        def job(conn: Connection) -> list[RobotRecord]:
            self.missions.load(conn)
            return robots_db.active(conn)

        for record in self.store.call_blocking(job):
            self._robots.place(record)
        restore_zones(self.zones, self.store)

    def tick(self) -> None:
        """Periodic housekeeping: due queued missions, expired obstacles, stuck robots."""
        self.obstacles.expire()
        for r in self._robots.by_id.values():
            self.missions.maybe_start(r)
        self.missions.reschedule_due()
        self._publish.alerts(self.holdups.stuck_alerts())

    def shutdown(self) -> None:
        self.traffic.close()
        self.missions.shutdown()

    # --- FleetSink -----------------------------------------------------------------

    def on_records(self, worker: int, records: Sequence[Record]) -> None:
        rest = []
        for rec in records:
            if isinstance(rec, RobotStateRec):
                self.holdups.saw(rec)
            else:
                rest.append(rec)
        self.ingest.on_records(rest)

    def raise_alerts(self, alerts: Sequence[AlertMsg]) -> None:
        """Alerts from outside the workers' records (a VDA 5050 vehicle's connection)."""
        self._publish.alerts(alerts)

    def on_worker_restarted(self, restart: WorkerRestart) -> None:
        self.recovery.on_worker_restarted(restart)

    # --- robots --------------------------------------------------------------------

    def robot_public(self, robot_id: str) -> RobotPublic:
        return self._robots.public(self._robots.get(robot_id))

    def robots_public(self) -> list[RobotPublic]:
        return [self._robots.public(r) for r in self._robots.by_id.values()]

    async def add_robot(
        self, robot_id: str, pose: Pose, vehicle: VehicleId | None = None
    ) -> RobotPublic:
        """A simulated robot, or (`vehicle`) a VDA 5050 vehicle."""
        return self._robots.public(await self._robots.add(robot_id, pose, vehicle))

    async def remove_robot(self, robot_id: str) -> None:
        await self._robots.remove(robot_id)
        self.holdups.forget(robot_id)

    def reset_robot(self, robot_id: str, pose: Pose) -> None:
        self._robots.reset(robot_id, pose)

    # --- missions ------------------------------------------------------------------

    async def create_mission(
        self,
        body: MissionCreate,
        raw_hash: str,
        idempotency_key: str | None,
        dry_run: bool = False,
    ) -> tuple[MissionCreated | MissionWhatIf, bool]:
        return await self.missions.create(body, raw_hash, idempotency_key, dry_run)

    async def cancel_mission(self, mission_id: str) -> MissionPublic:
        return await self.missions.cancel(mission_id)

    async def get_mission(self, mission_id: str) -> MissionDetail:
        return await self.missions.reader.detail(mission_id)

    async def list_missions(
        self,
        robot_id: str | None,
        status: str | None,
        since: datetime | None,
        limit: int,
        cursor: str | None,
    ) -> MissionPage:
        before = decode_cursor(cursor) if cursor is not None else None
        missions, next_seq, skipped = await self.missions.reader.page(
            robot_id, status, since, limit, before
        )
        return MissionPage(
            missions=missions,
            next_cursor=None if next_seq is None else encode_cursor(next_seq),
            skipped=skipped,
        )

    # --- obstacles -----------------------------------------------------------------

    def add_obstacle(self, body: ObstacleCreate) -> ObstaclePublic:
        robot = self._robots.get(body.robot_id) if body.robot_id is not None else None
        mission = self._robots.running(robot) if robot is not None else None
        return self.obstacles.create(body, robot, mission)

    def remove_obstacle(self, obstacle_id: str) -> None:
        self.obstacles.remove(obstacle_id)

    def obstacles_public(self) -> list[ObstaclePublic]:
        return self.obstacles.all_public()

    # --- reports -------------------------------------------------------------------

    def obstacle_model(self, with_history: bool = False) -> ObstacleModelPublic:
        """GET /history/obstacles: the obstacle model per zone, as learned so far."""
        return self.zones.public(with_history)

    def health(self, dashboard_port: int | None = None) -> Health:
        return reports.health(
            self.clock, self.backend, self.fab_map, len(self._robots.by_id), dashboard_port
        )

    def snapshot(self, robot_id: str | None = None) -> list[TelemetryMessage]:
        out = reports.snapshot(self._robots, self.missions, self.obstacles, self.fab_map, robot_id)
        first = out[0]
        if isinstance(first, SnapshotMsg):
            first.yields = [
                y
                for y in self.traffic.yields_out()
                if robot_id is None or robot_id in (y.robot_id, y.for_robot)
            ]
            first.reservations = [
                r
                for r in self.traffic.reservations_out()
                if robot_id is None or robot_id == r.robot_id
            ]
        return out


CURSOR_RE = re.compile(CURSOR_PATTERN)


def encode_cursor(seq: int) -> str:
    """A page's cursor: the sequence number (in decimal) the next page starts before."""
    return str(seq)


def decode_cursor(cursor: str) -> int:
    try:
        if CURSOR_RE.fullmatch(cursor) is None:  # ($ alone would let a final newline by)
            raise ValueError
        return int(cursor)
    except ValueError:
        raise Invalid(
            [
                field_error(
                    ("query", "cursor"),
                    "cursor is not one this service gave out: pass next_cursor from the "
                    "previous page unchanged.",
                    cursor,
                )
            ]
        ) from None


async def sleep_ticks(fleet: Fleet, period_s: float) -> None:
    while True:
        await asyncio.sleep(period_s)
        try:
            fleet.tick()
        except Exception:
            log.exception("The fleet's housekeeping failed.")
