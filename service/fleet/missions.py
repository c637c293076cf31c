"""The missions: created (checked on the map and planned once), queued, started, ended.

`MissionBook._to` is the one writer of a mission's status: it checks the transition, writes
the record, streams the change and, at an end, forgets the mission's alert state. It owns
the drafting and the choice of a robot (dispatch.py), the queues' predictions
(timetable.py), the schedule forecasts (chains.py) and the reads (reads.py, as
`MissionBook.reader`).
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import replace
from functools import partial
from typing import TYPE_CHECKING

from service.alerts import AlertEngine
from service.clock import Clock, iso_from_unix
from service.errors import Conflict
from service.fleet.chains import Chains
from service.fleet.dispatch import Dispatcher, Draft
from service.fleet.forecastlog import ForecastLog
from service.fleet.forecasts import ChainRunner, Forecaster
from service.fleet.onmap import nearest_fixture
from service.fleet.publish import Publisher
from service.fleet.reads import MissionReader
from service.fleet.robots import Robots
from service.fleet.schedule import Prediction, running_end_world
from service.fleet.state import MissionState, RobotState
from service.fleet.status import MissionStatus, check_transition
from service.fleet.timetable import Timetable
from service.fleet.views import live_public, try_public
from service.fleet.zonehistory import ZoneHistory
from service.messages import MissionMsg
from service.metrics import Metrics
from service.schemas import (
    DispatchPublic,
    MissionCreate,
    MissionCreated,
    MissionPublic,
    MissionWhatIf,
)
from service.store import learned
from service.store import missions as missions_db
from service.store.records import CompletedRoute, LegRecord, MissionRecord, pose_json
from service.store.writer import Store
from service.util import new_id
from service.workers.backend import WorkerBackend
from service.workers.protocol import StartedRec, StartFailedRec
from sim.planning import on_schedule
from sim.types import Pose

if TYPE_CHECKING:
    from service.store.db import Connection
    from sim.fabmap import FabMap

log = logging.getLogger(__name__)

S, Q, R = MissionStatus, MissionStatus.QUEUED, MissionStatus.RUNNING


def interrupted_reason(noticed_at: str) -> str:
    return f"The service stopped before the mission ended (noticed at {noticed_at})."


def interrupt(m: MissionRecord, noticed_at: str) -> None:
    """A queued or running mission whose service stopped: it ends at its last sample."""
    check_transition(m.status, S.INTERRUPTED)
    m.status = S.INTERRUPTED
    m.ended_at = m.last_seen_at or m.started_at or m.created_at
    if m.started_unix is not None and m.t_s is not None:
        m.ended_unix = m.started_unix + m.t_s / m.speed
    else:
        m.ended_unix = m.created_unix
    m.lateness_s = None
    m.reason = interrupted_reason(noticed_at)


class MissionBook:
    def __init__(
        self,
        clock: Clock,
        store: Store,
        backend: WorkerBackend,
        publish: Publisher,
        alerts: AlertEngine,
        robots: Robots,
        fab_map: FabMap,
        live: dict[str, MissionState],
        zones: ZoneHistory,
        forecast_samples: int,
        metrics: Metrics,
        forecast_pool: ChainRunner | None = None,
    ) -> None:
        self.clock = clock
        self.store = store
        self.backend = backend
        self.publish = publish
        self.alerts = alerts
        self.robots = robots
        self.fab_map = fab_map
        self.live = live  # queued and running, by id
        self.zones = zones  # the obstacle model, learned from the completed missions
        self._dispatching = asyncio.Lock()  # held by a dispatch from its choice to its queueing
        self.idempotency: dict[str, tuple[str, str]] = {}  # key -> (body hash, mission id)
        self.timetable = Timetable(clock, live, robots, alerts, publish, self._publish)
        self.metrics = metrics
        forecaster = Forecaster(
            fab_map,
            lambda: zones.model,
            forecast_samples,
            metrics.forecast.observe,
            forecast_pool,
        )
        self.chains = Chains(clock, live, robots, zones, self.timetable, forecaster)
        self.forecast_log = ForecastLog(clock, store, forecaster, lambda: zones.missions)
        self.dispatcher = Dispatcher(clock, fab_map, robots, self.timetable, self.chains)
        self.reader = MissionReader(clock, store, live, self.chains)

    # --- the lifecycle -------------------------------------------------------------

    def _to(self, m: MissionState, status: MissionStatus) -> None:
        """The one writer of a mission's status (its record's other fields set before)."""
        check_transition(m.status, status)
        m.record.status = status
        m.starting = False
        log.info(
            "Mission %s on robot %s: %s.",
            m.id,
            m.robot_id,
            status.value,
            extra={"robot_id": m.robot_id, "mission_id": m.id, "status": status.value},
        )
        if status.ended:
            self.live.pop(m.id, None)
            self.alerts.forget(m.id)
            self.metrics.missions.labels(status.value).inc()
        self._save(m)
        self._publish(m)

    def _publish(self, m: MissionState) -> None:
        shown = try_public(m.record, m.legs)
        if shown is not None:
            self.publish.telemetry(MissionMsg(mission=shown))

    def _end(
        self,
        m: MissionState,
        status: MissionStatus,
        t_s: float | None,
        lateness_s: float | None,
        reason: str | None,
    ) -> None:
        now_unix = self.clock.unix_now()
        if m.started_world is not None and t_s is not None:
            now_unix = self.clock.wall_of(m.started_world + t_s)
        rec = m.record
        rec.lateness_s = lateness_s
        rec.ended_at = iso_from_unix(now_unix)
        rec.ended_unix = now_unix
        rec.reason = reason
        if t_s is not None:
            rec.t_s = t_s
        self._to(m, status)

    def _save(self, m: MissionState, *fields: str) -> None:
        rec = m.record
        self.store.submit(lambda conn: missions_db.update(conn, rec, fields))

    def save_progress(self, m: MissionState) -> None:
        self._save(m, "margin_s", "lateness_s", "leg", "t_s", "last_seen_at")

    def load(self, conn: Connection) -> None:
        """At start: a row that cannot be shown is repaired (marked failed); what the last
        process left queued or running ends interrupted."""
        noticed = iso_from_unix(self.clock.unix_now())
        for mid in missions_db.repair_unshowable(conn, noticed):
            log.warning("Mission %r had times that cannot be shown: marked failed.", mid,
                        extra={"mission_id": mid})  # fmt: skip
        for record in missions_db.unfinished(conn):
            interrupt(record, noticed)
            missions_db.update(conn, record)
        for key, digest, mid in missions_db.idempotency_keys(conn):
            self.idempotency[key] = (digest, mid)

    def shutdown(self) -> None:
        """The process is stopping: what still runs ends `interrupted`, at its last sample."""
        noticed = iso_from_unix(self.clock.unix_now())
        for m in list(self.live.values()):
            r = self.robots.by_id.get(m.robot_id)
            if r is not None:
                r.mission_id = None
                r.queue.clear()
            interrupt(m.record, noticed)
            self.live.pop(m.id, None)
            rec = m.record
            self.store.submit(partial(missions_db.update, m=rec))

    # --- create --------------------------------------------------------------------

    def plan_start(self, r: RobotState) -> Pose:
        """Where the robot's next mission starts: where its queue ends, or where it is."""
        return self.timetable.plan_start(r)

    async def create(
        self,
        body: MissionCreate,
        raw_hash: str,
        idempotency_key: str | None,
        dry_run: bool = False,
    ) -> tuple[MissionCreated | MissionWhatIf, bool]:
        """Check, plan and queue a mission; (mission, created). Raises on bad input.

        `dry_run`: the same checks and plan, and the answer the mission would get, with
        nothing stored, queued, published or alerted (its Idempotency-Key is not used)."""
        if idempotency_key is not None and not dry_run:
            replay = await self._replay(idempotency_key, raw_hash)
            if replay is not None:
                return replay, False
        dispatch: DispatchPublic | None = None
        if body.robot_id is not None:
            d = self.dispatcher.draft(body, self.robots.get(body.robot_id))
            if dry_run:
                fc = await self.dispatcher.forecast(d, raw_hash)
                return self.reader.what_if(d, fc, None), False
            m = self._queue(body, d, raw_hash, idempotency_key, dispatch)
        else:
            # One dispatch at a time: two missions posted without a robot are queued in
            # the order they came, each chosen on the queues the one before left.
            async with self._dispatching:
                choice = await self.dispatcher.choose(body, raw_hash)
                d, dispatch = choice.best.draft, choice.dispatch
                if dry_run:
                    return self.reader.what_if(d, choice.best.forecast, dispatch), False
                if idempotency_key is not None:  # a retry came in during the forecasts
                    replay = await self._replay(idempotency_key, raw_hash)
                    if replay is not None:
                        return replay, False
                # Planned again on the robot chosen: the forecasts took time, and a
                # deadline fixed at submit must not count it as a late start.
                d = self.dispatcher.draft(body, d.robot, d.deadline_world - d.start_world)
                m = self._queue(body, d, raw_hash, idempotency_key, dispatch)
        record, legs = m.record, m.legs
        await self.store.call(lambda conn: missions_db.insert(conn, record, legs))
        self._publish(m)
        self.maybe_start(d.robot)
        # The forecast once the mission is queued (or its start is on its way): its cost
        # never delays the start. It is forecast behind what was forecast of the queue.
        made = await self.chains.forecast_of(m, just_queued=True)
        self.forecast_log.at_submit(m, made)  # kept, to be judged when the mission ends
        return self.reader.created_of(m, made), True

    async def _replay(self, idempotency_key: str, raw_hash: str) -> MissionCreated | None:
        """The mission created before with this key and body (409 for another body)."""
        seen = self.idempotency.get(idempotency_key)
        if seen is None:
            return None
        if seen[0] != raw_hash:
            raise Conflict(
                f"Idempotency-Key {idempotency_key!r} was already used with another "
                f"body (mission {seen[1]!r}): use a new key for a new mission."
            )
        return await self.reader.created(seen[1])

    def _queue(
        self,
        body: MissionCreate,
        d: Draft,
        raw_hash: str,
        idempotency_key: str | None,
        dispatch: DispatchPublic | None,
    ) -> MissionState:
        """Queue the mission drafted on its robot, in the turn of the loop it was drafted
        in: two missions posted for a robot queue in the order they came."""
        r = d.robot
        mid = new_id("m")
        now_unix = self.clock.unix_now()
        record = MissionRecord(
            id=mid,
            robot_id=r.id,
            status=Q,
            policy=body.policy,
            start=d.spec.start,
            waypoints=d.spec.waypoints,
            disturbances=d.spec.disturbances,
            deadline_s=d.deadline_world - d.start_world,
            margin_start_s=d.margin_s,
            speed=self.clock.speed,
            margin_s=d.margin_s,
            created_at=iso_from_unix(now_unix),
            created_unix=now_unix,
            start_at=d.start_at_iso,
            expected_start_unix=self.clock.wall_of(d.start_world),
            idempotency_key=idempotency_key,
            body_hash=raw_hash if idempotency_key else None,
            due_at=d.due_iso,
            deadline_unix=d.deadline_unix,
            submitted_start_unix=self.clock.wall_of(d.start_world),
            submitted_margin_s=d.margin_s,
            predicted_lateness_s=d.predicted_lateness_s,
        )
        legs = [LegRecord.of_plan(mid, leg) for leg in d.plan.legs]
        m = MissionState(
            record,
            legs,
            d.spec,
            d.plan,
            deadline_world=d.deadline_world,
            submitted_start_world=d.start_world,
            start_at_world=d.start_at_world,
            dispatch=dispatch,
            seed_key=self.chains.seed_key(d.robot, raw_hash),
        )
        self.live[mid] = m
        r.queue.append(mid)
        log.info("Mission %s on robot %s: queued.", mid, r.id,
                 extra={"robot_id": r.id, "mission_id": mid, "status": Q.value})  # fmt: skip
        if idempotency_key is not None:
            self.idempotency[idempotency_key] = (raw_hash, mid)
        self.reschedule(r, publish=False)
        return m

    # --- queue ---------------------------------------------------------------------

    def predictions(self, r: RobotState) -> list[Prediction]:
        return self.timetable.predictions(r)

    def expected_end_world(self, r: RobotState) -> float:
        """When the robot's queue is predicted to be done, in world time."""
        return self.timetable.expected_end_world(r)

    def mark(self, r: RobotState) -> None:
        """The robot's running mission has a new margin: its queue is predicted again soon."""
        self.timetable.mark(r)

    def reschedule_due(self) -> None:
        self.timetable.reschedule_due()

    def reschedule(self, r: RobotState, publish: bool = True) -> None:
        self.timetable.reschedule(r, publish)

    def maybe_start(self, r: RobotState) -> None:
        """Send the robot its next queued mission, if it is free and the mission is due."""
        if r.mission_id is not None or not r.queue:
            return
        m = self.live[r.queue[0]]
        if m.start_at_world is not None and m.start_at_world > self.clock.now():
            return  # the ticker starts it when its time comes
        r.queue.popleft()
        r.mission_id = m.id
        m.starting = True
        self.alerts.left_queue(m.id)
        self.backend.start_mission(
            r.id, m.id, m.spec, m.plan, m.deadline_world, self.timetable.start_of(r, m)
        )

    # --- what the robot says -------------------------------------------------------

    def on_started(self, r: RobotState, rec: StartedRec) -> None:
        m = self.live.get(rec.mission_id)
        if m is None or r.mission_id != rec.mission_id:
            return  # cancelled before it started: the cancel is on its way
        # The plan runs on the mission's schedule, as the worker runs it (the same function
        # of the same times): a late start is planned as a delay to recover.
        base = rec.plan if rec.plan is not None else m.plan
        plan = on_schedule(base, m.deadline_world - rec.world_t_s)
        if rec.plan is not None:  # the robot was elsewhere: it planned again from there
            m.spec = replace(m.spec, start=rec.start)
        if rec.plan is not None or plan.legs is not m.plan.legs:
            m.legs = [LegRecord.of_plan(m.id, leg) for leg in plan.legs]
            legs = m.legs
            mid = m.id
            self.store.submit(lambda conn: missions_db.replace_legs(conn, mid, legs))
        m.plan = plan
        m.started_world = rec.world_t_s
        started_unix = self.clock.wall_of(rec.world_t_s)
        rec_m = m.record
        rec_m.started_unix = started_unix
        rec_m.started_at = iso_from_unix(started_unix)
        rec_m.start = rec.start
        rec_m.deadline_s = plan.deadline_s
        rec_m.margin_start_s = plan.margin_start_s
        rec_m.margin_s = plan.margin_start_s
        rec_m.predicted_lateness_s = max(0.0, -plan.margin_start_s)
        rec_m.predicted_end_unix = self.clock.wall_of(
            running_end_world(
                rec.world_t_s, plan.legs[-1].planned_end_s, m.deadline_world, plan.margin_start_s
            )
        )
        rec_m.t_s = 0.0
        rec_m.leg = 1
        # What the start cost: the wait behind the mission that held the robot past the
        # predicted start, then the robot's own delay.
        submitted = m.submitted_start_world
        ahead = r.freed_by if r.free_world > submitted else None
        queue_s = max(0.0, min(r.free_world, rec.world_t_s) - submitted) if ahead else 0.0
        m.causes.started(
            rec_m.submitted_margin_s if rec_m.submitted_margin_s is not None else 0.0,
            queue_s,
            ahead,
            rec.world_t_s - submitted - queue_s,
            nearest_fixture(self.fab_map, rec.start.x, rec.start.y),
        )
        self._to(m, R)
        self.forecast_log.at_start(m)
        self.reschedule(r)

    def on_start_failed(self, r: RobotState, rec: StartFailedRec) -> None:
        m = self.live.get(rec.mission_id)
        if m is None:
            return
        if r.mission_id == rec.mission_id:
            r.mission_id = None
            r.free_world, r.freed_by = self.clock.now(), m.id
        # The robot is not where the mission was checked from (after a cancel, say): the
        # plan from its real pose failed the map or t_min check, so it never drives it.
        reason = f"The plan failed from the robot's actual pose: {rec.message}"
        self.publish.event(
            r.id,
            rec.mission_id,
            None,
            iso_from_unix(self.clock.unix_now()),
            "mission_failed",
            {
                "reason": reason,
                "pose": pose_json(r.pose),
                "problems": [
                    {"index": p.index, "field": p.field, "message": p.message, "t_min_s": p.t_min_s}
                    for p in rec.problems
                ],
            },
        )
        self._end(m, S.FAILED, None, None, reason)
        self.maybe_start(r)
        self.reschedule(r)

    def on_completed(self, r: RobotState, m: MissionState, t_s: float, lateness_s: float) -> None:
        if r.mission_id == m.id:
            r.mission_id = None
            if m.started_world is not None:
                r.free_world, r.freed_by = m.started_world + t_s, m.id
        rec = m.record
        if lateness_s > 0:
            rec.margin_s = -lateness_s
        rec.predicted_lateness_s = lateness_s
        rec.causes = m.causes.final(lateness_s)
        self._end(m, S.COMPLETED, t_s, lateness_s, None)
        self.metrics.mission_lateness.observe(lateness_s)
        start = m.spec.start
        route = ((start.x, start.y), *((w.x, w.y) for w in m.spec.waypoints))
        lesson = self.zones.add(CompletedRoute(route, tuple(m.obstacle_events), m.id))
        self.store.submit(partial(learned.record, lessons=[lesson]))  # after the row's status
        self.zones.relearn()
        self.maybe_start(r)
        self.reschedule(r)

    # --- cancel --------------------------------------------------------------------

    async def cancel(self, mission_id: str) -> MissionPublic:
        m = self.live.get(mission_id)
        if m is None:
            found = await self.reader.get(mission_id)
            raise Conflict(
                f"Mission {mission_id!r} has already ended ({found.status}): there is "
                "nothing to cancel."
            )
        r = self.robots.get(m.robot_id)
        t_s = None
        if r.mission_id == mission_id:
            if r.tel is not None:
                t_s = r.tel.t_s if r.tel.t_s is not None and math.isfinite(r.tel.t_s) else None
            self.backend.cancel_mission(r.id, mission_id)
            r.mission_id = None
            r.free_world, r.freed_by = self.clock.now(), mission_id
        else:
            r.queue.remove(mission_id)
        self._end(m, S.CANCELLED, t_s, None, "Cancelled through the API.")
        self.maybe_start(r)
        self.reschedule(r)
        return live_public(m)
