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
    OtherCauses,
    RobotLateness,
    WorkerHealth,
    ZoneLateness,
)
from service.store import causes, history, rollups
from service.store.db import Connection
from service.store.writer import Store
from service.util import jsonable_fields, unix_of
from service.workers.backend import WorkerBackend

if TYPE_CHECKING:
    from sim.fabmap import FabMap

Conn = Connection


TOP_CAUSES = 20  # causes GET /history/lateness lists by name unless asked for another number


async def lateness_report(
    store: Store,
    robot_id: str | None,
    since: datetime | None,
    until: datetime | None,
    top_causes: int = TOP_CAUSES,
) -> LatenessReport:
    """Lateness over the missions ended in [since, until), from the rollups
    (`service.store.rollups`): the same figures as summing the missions one by one; the
    `top_causes` largest causes by name and the others summed (`service.store.causes`)."""
    window = history.EndedWindow(
        robot_id,
        None if since is None else unix_of(since),
        None if until is None else unix_of(until),
    )

    def read(conn: Conn) -> tuple[rollups.LatenessSums, causes.CauseRows]:
        return rollups.lateness_sums(conn, window), causes.cause_rows(conn, window, top_causes)

    sums, top = await store.call(read)
    delay_by_cause: dict[str, dict[str, float]] = {}
    for (rid, cause), (_, delay_s) in sorted(sums.delays.items()):
        delay_by_cause.setdefault(rid, {"bypass": 0.0, "wait": 0.0})
        delay_by_cause[rid][cause] = delay_by_cause[rid].get(cause, 0.0) + delay_s
    by_robot_kind: dict[str, dict[str, float]] = {}
    zones: dict[str | None, list[float]] = {}  # zone -> [missions, share, delay]
    zone_kinds: dict[str | None, dict[str, float]] = {}
    for (rid, kind, zone), (_, share_s, delay_s) in sorted(
        sums.kinds.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] or "")
    ):
        mine = by_robot_kind.setdefault(rid, {})
        mine[kind] = mine.get(kind, 0.0) + share_s
        z = zones.setdefault(zone, [sums.zones.get(zone, 0), 0.0, 0.0])
        z[1] += share_s
        z[2] += delay_s
        kinds = zone_kinds.setdefault(zone, {})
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
                lateness_by_kind_s=by_robot_kind.get(rid, {}),
            )
        )
    return LatenessReport(
        since=None if window.since_unix is None else iso_from_unix(window.since_unix),
        until=None if window.until_unix is None else iso_from_unix(window.until_unix),
        robots=robots,
        by_cause=[cause_public(c) for c in top.rows],
        other_causes=other_causes(top),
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


async def cause_page(
    store: Store,
    window: history.EndedWindow,
    kind: str | None,
    limit: int,
    after: causes.CauseKey | None,
) -> tuple[list[CauseLateness], int, causes.CauseKey | None]:
    """A page of the window's causes (of `kind`, or all) in the report's order, after
    `after`; how many there are; and the key of the page's last one (None when no more)."""
    page = await store.call(lambda conn: causes.cause_rows(conn, window, limit + 1, kind, after))
    rows = page.rows[:limit]
    more = len(page.rows) > limit
    last = (rows[-1].lateness_share_s, rows[-1].cause) if more and rows else None
    return [cause_public(c) for c in rows], page.distinct, last


def cause_public(c: causes.CauseSum) -> CauseLateness:
    return CauseLateness(
        cause=c.cause, missions=c.missions, lateness_share_s=c.lateness_share_s, delay_s=c.delay_s
    )


def other_causes(top: causes.CauseRows) -> OtherCauses:
    """The window's causes not in `top.rows` (its first page), summed: the sums in all
    less the rows'; nothing when every cause is listed."""
    left = top.distinct - len(top.rows)
    if left <= 0:
        return OtherCauses(causes=0, missions=0, lateness_share_s=0.0, delay_s=0.0)
    return OtherCauses(
        causes=left,
        missions=top.total.missions - sum(c.missions for c in top.rows),
        lateness_share_s=max(
            0.0, top.total.lateness_share_s - sum(c.lateness_share_s for c in top.rows)
        ),
        delay_s=max(0.0, top.total.delay_s - sum(c.delay_s for c in top.rows)),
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
        map=jsonable_fields(fab_map.to_dict()),
    )
    profiles: list[ProfileMsg] = [r.profile for r in shown_robots if r.profile is not None]
    return [first, *profiles]
