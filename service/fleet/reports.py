"""What the fleet reports: lateness over ended missions, its health, a stream snapshot."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING

from service.alerts import ON_TIME_TOLERANCE_S
from service.clock import Clock, iso_from_unix
from service.fleet.missions import MissionBook
from service.fleet.obstacles import Obstacles
from service.fleet.robots import Robots
from service.fleet.status import MissionStatus
from service.fleet.views import try_public
from service.messages import ProfileMsg, SnapshotMsg, TelemetryMessage
from service.schemas import Health, LatenessReport, RobotLateness, WorkerHealth
from service.store import history
from service.store.writer import Store
from service.util import jsonable, percentile, unix_of
from service.workers.backend import WorkerBackend

if TYPE_CHECKING:
    from sim.world import FabMap


def delay_cause(action: str) -> str:
    """The cause an obstacle's delay counts under: the action the robot took."""
    return "wait" if action == "wait" else "bypass" if action.startswith("bypass") else action


async def lateness_report(
    store: Store, robot_id: str | None, since: datetime | None, until: datetime | None
) -> LatenessReport:
    window = history.EndedWindow(
        robot_id,
        None if since is None else unix_of(since),
        None if until is None else unix_of(until),
    )
    ended, delays = await store.call(lambda conn: history.ended_missions(conn, window))
    count: dict[str, int] = {}
    lateness: dict[str, list[float]] = {}
    for m in ended:
        count[m.robot_id] = count.get(m.robot_id, 0) + 1
        lat = lateness.setdefault(m.robot_id, [])
        if m.status is MissionStatus.COMPLETED:
            lat.append(m.lateness_s or 0.0)
    by_cause: dict[str, dict[str, float]] = {}
    for d in delays:
        bucket = by_cause.setdefault(d.robot_id, {"bypass": 0.0, "wait": 0.0})
        cause = delay_cause(d.action)
        bucket[cause] = bucket.get(cause, 0.0) + d.delay_s
    robots = []
    for rid in sorted(count):
        lat = lateness[rid]
        late = [x for x in lat if x > ON_TIME_TOLERANCE_S]
        robots.append(
            RobotLateness(
                robot_id=rid,
                missions=count[rid],
                completed=len(lat),
                on_time=len(lat) - len(late),
                late=len(late),
                mean_lateness_s=(sum(lat) / len(lat)) if lat else None,
                p95_lateness_s=percentile(lat, 95.0) if lat else None,
                max_lateness_s=max(lat) if lat else None,
                delay_by_cause_s=by_cause.get(rid, {"bypass": 0.0, "wait": 0.0}),
            )
        )
    return LatenessReport(
        since=None if window.since_unix is None else iso_from_unix(window.since_unix),
        until=None if window.until_unix is None else iso_from_unix(window.until_unix),
        robots=robots,
    )


def health(
    clock: Clock, backend: WorkerBackend, fab_map: FabMap, robots: int, dashboard_port: int | None
) -> Health:
    workers = [
        WorkerHealth(
            index=w.index,
            pid=w.pid,
            alive=w.alive,
            restarts=w.restarts,
            robots=list(w.robots),
            steps=w.steps,
            late_steps=w.late_steps,
        )
        for w in backend.status()
    ]
    return Health(
        status="ok" if all(w.alive for w in workers) else "degraded",
        world_t_s=clock.now(),
        speed=clock.speed,
        map=fab_map.name,
        robots=robots,
        dashboard_port=dashboard_port,
        workers=workers,
    )


def snapshot(
    robots: Robots,
    missions: MissionBook,
    obstacles: Obstacles,
    fab_map: FabMap,
    robot_id: str | None = None,
) -> list[TelemetryMessage]:
    """The snapshot message, then the latest profile of each robot that has one."""

    def wanted(rid: str) -> bool:
        return robot_id is None or rid == robot_id

    first = SnapshotMsg(
        robots=[robots.public(r) for r in robots.by_id.values() if wanted(r.id)],
        missions=[
            shown
            for m in missions.live.values()
            if wanted(m.robot_id) and (shown := try_public(m.record, m.legs)) is not None
        ],
        obstacles=obstacles.all_public(),
        map=jsonable(fab_map.to_dict()),
    )
    profiles: list[ProfileMsg] = [
        r.profile for r in robots.by_id.values() if r.profile is not None and wanted(r.id)
    ]
    return [first, *profiles]
