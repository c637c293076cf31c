"""What the fleet reports: lateness over ended missions, its health, a stream snapshot."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING

from service.clock import Clock, iso_from_unix
from service.fleet.missions import MissionBook
from service.fleet.obstacles import Obstacles
from service.fleet.robots import Robots
from service.fleet.state import MissionState
from service.fleet.views import try_public
from service.messages import ProfileMsg, SnapshotMsg, TelemetryMessage
from service.schemas import (
    CauseLateness,
    Health,
    LatenessReport,
    RobotLateness,
    WorkerHealth,
    ZoneLateness,
)
from service.store import history, rollups
from service.store.writer import Store
from service.util import jsonable, unix_of
from service.workers.backend import WorkerBackend

if TYPE_CHECKING:
    from sim.fabmap import FabMap


async def lateness_report(
    store: Store, robot_id: str | None, since: datetime | None, until: datetime | None
) -> LatenessReport:
    """Lateness over the missions ended in [since, until), from the rollups
    (`service.store.rollups`): the same figures as summing the missions one by one."""
    window = history.EndedWindow(
        robot_id,
        None if since is None else unix_of(since),
        None if until is None else unix_of(until),
    )
    sums = await store.call(lambda conn: rollups.lateness_sums(conn, window))
    delay_by_cause: dict[str, dict[str, float]] = {}
    for (rid, cause), (_, delay_s) in sorted(sums.delays.items()):
        delay_by_cause.setdefault(rid, {"bypass": 0.0, "wait": 0.0})
        delay_by_cause[rid][cause] = delay_by_cause[rid].get(cause, 0.0) + delay_s
    by_robot_cause: dict[str, dict[str, float]] = {}
    causes: dict[str, list[float]] = {}  # cause -> [missions, share, delay]
    zones: dict[str | None, list[float]] = {}  # zone -> [missions, share, delay]
    zone_kinds: dict[str | None, dict[str, float]] = {}
    for (rid, cause, zone), (n, share_s, delay_s) in sorted(
        sums.causes.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] or "")
    ):
        mine = by_robot_cause.setdefault(rid, {})
        mine[cause] = mine.get(cause, 0.0) + share_s
        row = causes.setdefault(cause, [0, 0.0, 0.0])
        row[0] += n
        row[1] += share_s
        row[2] += delay_s
        z = zones.setdefault(zone, [sums.zones.get(zone, 0), 0.0, 0.0])
        z[1] += share_s
        z[2] += delay_s
        kinds = zone_kinds.setdefault(zone, {})
        kind = cause.partition(":")[0]
        kinds[kind] = kinds.get(kind, 0.0) + share_s
    robots = []
    for rid in sorted(sums.robots):
        r = sums.robots[rid]
        robots.append(
            RobotLateness(
                robot_id=rid,
                missions=r.missions,
                completed=r.completed,
                on_time=r.completed - r.late,
                late=r.late,
                mean_lateness_s=(r.lateness_s / r.completed) if r.completed else None,
                p95_lateness_s=r.p95_lateness_s,
                max_lateness_s=r.max_lateness_s,
                delay_by_cause_s=delay_by_cause.get(rid, {"bypass": 0.0, "wait": 0.0}),
                lateness_by_cause_s=by_robot_cause.get(rid, {}),
            )
        )
    return LatenessReport(
        since=None if window.since_unix is None else iso_from_unix(window.since_unix),
        until=None if window.until_unix is None else iso_from_unix(window.until_unix),
        robots=robots,
        by_cause=[
            CauseLateness(cause=c, missions=int(v[0]), lateness_share_s=v[1], delay_s=v[2])
            for c, v in sorted(causes.items(), key=lambda kv: (-kv[1][1], kv[0]))
        ],
        by_zone=[
            ZoneLateness(
                zone=z,
                missions=int(v[0]),
                lateness_share_s=v[1],
                delay_s=v[2],
                causes=zone_kinds.get(z, {}),
            )
            for z, v in sorted(zones.items(), key=lambda kv: (-kv[1][1], kv[0] or ""))
        ],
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
            send_blocked_s=round(w.send_blocked_s, 3),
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


SNAPSHOT_QUEUED_MAX = 100  # queued missions a snapshot lists; GET /missions pages the rest


def snapshot(
    robots: Robots,
    missions: MissionBook,
    obstacles: Obstacles,
    fab_map: FabMap,
    robot_id: str | None = None,
    queued_max: int = SNAPSHOT_QUEUED_MAX,
) -> list[TelemetryMessage]:
    """The snapshot message, then each robot's latest profile; bounded however long the
    queues are: every robot's current mission and at most `queued_max` queued ones (the
    next of every robot first), with `queued_total` saying how many are queued."""
    shown_robots = [r for r in robots.by_id.values() if robot_id is None or r.id == robot_id]
    live = missions.live
    current = [live[r.mission_id] for r in shown_robots if r.mission_id in live]
    queued: list[MissionState] = []
    queues = [r.queue for r in shown_robots if r.queue]
    depth = 0
    while queues and len(queued) < queued_max:  # the next of every robot, then the one after
        for q in queues:
            if depth < len(q) and len(queued) < queued_max:
                queued.append(live[q[depth]])
        depth += 1
        queues = [q for q in queues if len(q) > depth]
    first = SnapshotMsg(
        robots=[robots.public(r) for r in shown_robots],
        missions=[
            shown for m in current + queued if (shown := try_public(m.record, m.legs)) is not None
        ],
        queued_total=sum(len(r.queue) for r in shown_robots),
        obstacles=obstacles.all_public(),
        map=jsonable(fab_map.to_dict()),
    )
    profiles: list[ProfileMsg] = [r.profile for r in shown_robots if r.profile is not None]
    return [first, *profiles]
