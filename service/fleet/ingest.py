"""Worker records -> live state, stream messages, alerts and history rows."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

from service.alerts import AlertEngine
from service.clock import Clock, iso_from_unix
from service.fleet.causes import UNCONFIRMED, obstacle_cause, robot_cause
from service.fleet.missions import MissionBook
from service.fleet.obstacles import Obstacles
from service.fleet.onmap import nearest_fixture
from service.fleet.publish import Publisher
from service.fleet.robots import Robots
from service.fleet.state import MissionState, RobotState
from service.fleet.zonehistory import OBSTACLE_EVENTS
from service.messages import AlertMsg, PoseMsg, ProfileMsg, Velocity
from service.metrics import Metrics
from service.store import history
from service.store import missions as missions_db
from service.store import robots as robots_db
from service.store.records import EventRecord, TelemetryRecord
from service.store.writer import Store
from service.util import finite, jsonable_fields
from service.workers.protocol import (
    HISTORY,
    PUBLISH,
    CheckpointRec,
    EventRec,
    ProfileRec,
    Record,
    SpawnRec,
    StartedRec,
    StartFailedRec,
    TelemetryRec,
    TelemetrySample,
)
from sim.causes import UNKNOWN
from sim.events import SpeedProfile
from sim.types import Pose

log = logging.getLogger(__name__)

# the events that begin or end a delay, booked to its cause
DELAY_EVENTS = frozenset({"obstacle_detected", "obstacle_cleared", "yield_started", "yield_ended"})
# [s] of mission time: a wait for a robot begun this soon after the wait for the rules' first
# decision ended is that wait's sequel (the order that ended it held the robot further on)
RELEASE_TO_WAIT_S = 5.0


def _floats(values: tuple[float, ...]) -> list[float]:
    """The stream's numbers of a profile: a non-finite one as NaN (sent as null)."""
    return [float(v) if math.isfinite(v) else math.nan for v in values]


class Ingest:
    def __init__(
        self,
        clock: Clock,
        store: Store,
        publish: Publisher,
        alerts: AlertEngine,
        robots: Robots,
        missions: MissionBook,
        obstacles: Obstacles,
        metrics: Metrics,
    ) -> None:
        self.clock = clock
        self.store = store
        self.publish = publish
        self.alerts = alerts
        self.robots = robots
        self.missions = missions
        self.obstacles = obstacles
        self.metrics = metrics

    def mission_time(self, m: MissionState | None, t_s: float | None) -> str:
        """ISO 8601 wall time of a mission's sim time `t_s` (now when unknown)."""
        if m is not None and m.started_world is not None and t_s is not None:
            return self.clock.iso(m.started_world + t_s)
        return iso_from_unix(self.clock.unix_now())

    def on_records(self, records: Sequence[Record]) -> None:
        for rec in records:
            try:
                self._on_record(rec)
            except Exception:
                robot_id = getattr(rec, "robot_id", None)
                log.exception(
                    "Could not handle the worker record %s of robot %s.",
                    type(rec).__name__,
                    robot_id,
                    extra={"robot_id": robot_id},
                )

    def _on_record(self, rec: Record) -> None:
        robot_id = getattr(rec, "robot_id", None)
        r = self.robots.by_id.get(robot_id) if robot_id is not None else None
        if r is None:
            return
        step = rec.checkpoint.k if isinstance(rec, CheckpointRec) else getattr(rec, "k", None)
        if step is not None and not isinstance(rec, StartedRec):
            if step <= r.replay_until:
                return  # a repeat of a step past the checkpoint a restart resumed from
            r.high_k = max(r.high_k, step)
        match rec:
            case TelemetryRec(telemetry=tel, flags=flags, made_s=made_s):
                self._on_telemetry(r, tel, flags, made_s)
            case EventRec(mission_id=mid, t_s=t_s, kind=kind, data=data, made_s=made_s):
                self._on_event(r, mid, t_s, kind, data, made_s)
            case ProfileRec(mission_id=mid, profile=profile):
                self._on_profile(r, mid, profile)
            case SpawnRec(obstacle=obstacle):
                self.obstacles.add(obstacle, r.id)
            case CheckpointRec(checkpoint=ckpt):
                r.ckpt = ckpt
            case StartedRec():
                self.missions.on_started(r, rec)
            case StartFailedRec():
                self.missions.on_start_failed(r, rec)

    def _alerts(self, alerts: list[AlertMsg], made_s: float) -> None:
        """Publish the alerts raised on a worker's record made at Unix time `made_s`, and
        time how long after it they reach the alerts stream."""
        if not alerts:
            return
        self.publish.alerts(alerts)
        if made_s > 0.0:
            latency = max(0.0, time.time() - made_s)
            for _ in alerts:
                self.metrics.alert_latency.observe(latency)

    def _on_telemetry(self, r: RobotState, tel: TelemetrySample, flags: int, made_s: float) -> None:
        r.tel = tel
        r.pose = Pose(tel.x, tel.y, tel.theta)
        m = self.robots.running(r)
        if m is None or m.id != tel.mission_id:
            m = None
        t_s = finite(tel.t_s) if m is not None else None
        margin = finite(tel.margin_s)
        when = self.mission_time(m, t_s)
        if m is not None:
            rec = m.record
            rec.margin_s = margin
            rec.lateness_s = None if margin is None else max(0.0, -margin)
            rec.leg = tel.leg
            rec.t_s = t_s
            rec.last_seen_at = when
            if margin is not None:
                rec.predicted_lateness_s = rec.lateness_s
                m.causes.sample(margin)
                self.missions.mark(r)
            if t_s is not None:
                self._alerts(
                    self.alerts.on_sample(r.id, m.id, t_s, when, margin, rec.deadline_s), made_s
                )
        on_mission = m is not None
        if flags & PUBLISH:
            self.publish.telemetry(
                PoseMsg(
                    robot_id=r.id,
                    mission_id=m.id if m is not None else None,
                    t_s=t_s,
                    time=when,
                    x=tel.x,
                    y=tel.y,
                    theta=tel.theta,
                    velocity=Velocity(tel.vx, tel.vy, tel.omega),
                    speed_mps=finite(tel.speed_mps),
                    v_ref_mps=finite(tel.v_ref_mps),
                    mode=tel.mode if on_mission else "idle",
                    leg=tel.leg if on_mission else None,
                    margin_s=margin if on_mission else None,
                    lateness_s=finite(tel.lateness_s) if on_mission else None,
                )
            )
            if made_s > 0.0:
                self.metrics.telemetry_latency.observe(max(0.0, time.time() - made_s))
        if flags & HISTORY:
            self._keep(r, m, t_s, when, tel)

    def _keep(
        self,
        r: RobotState,
        m: MissionState | None,
        t_s: float | None,
        when: str,
        tel: TelemetrySample,
    ) -> None:
        unix = self.clock.unix_now()
        if m is not None and m.started_world is not None and t_s is not None:
            unix = self.clock.wall_of(m.started_world + t_s)
        row = TelemetryRecord(
            mission_id=m.id if m else None,
            robot_id=r.id,
            t_s=t_s,
            time=when,
            unix=unix,
            x=tel.x,
            y=tel.y,
            theta=tel.theta,
            speed_mps=finite(tel.speed_mps) or 0.0,
            mode=tel.mode or "idle",
            leg=tel.leg,
            margin_s=finite(tel.margin_s),
            lateness_s=finite(tel.lateness_s),
            v_ref_mps=finite(tel.v_ref_mps),
        )
        pose, rid = r.pose, r.id
        self.store.submit(lambda conn: history.insert_telemetry(conn, row))
        self.store.submit(lambda conn: robots_db.update_pose(conn, rid, pose))
        if m is not None:
            self.missions.save_progress(m)

    def _on_profile(self, r: RobotState, mission_id: str | None, p: SpeedProfile) -> None:
        """Streamed and kept for the snapshots; too bulky for the history (replans are kept)."""
        msg = ProfileMsg(
            robot_id=r.id,
            mission_id=mission_id,
            reason=p.reason,
            t_s=_floats(p.times_s),
            v_mps=_floats(p.speeds_mps),
        )
        r.profile = msg
        self.publish.telemetry(msg)

    def _on_event(
        self,
        r: RobotState,
        mission_id: str | None,
        t_s: float,
        kind: str,
        raw: dict[str, object],
        made_s: float,
    ) -> None:
        m = self.missions.live.get(mission_id) if mission_id is not None else None
        when = self.mission_time(m, t_s)
        data: dict[str, object] = jsonable_fields(raw)
        if m is not None and kind in DELAY_EVENTS:
            self._delay_cause(r, m, kind, data, t_s)
        self.publish.event(r.id, mission_id, t_s, when, kind, data)
        if m is None:
            return
        if kind in OBSTACLE_EVENTS:  # what the obstacle model learns once it completes
            m.obstacle_events.append(EventRecord(m.id, r.id, t_s, when, kind, data))
        if kind == "leg_completed":
            self._leg_completed(m, data)
        elif kind == "mission_completed":
            self._mission_completed(r, m, t_s, when, data, made_s)

    def _delay_cause(
        self, r: RobotState, m: MissionState, kind: str, data: dict[str, object], t_s: float
    ) -> None:
        """Name what delays the robot in the event (`data["cause"]`), and book the
        mission's lateness to it from its detection to its clearing."""
        if kind in ("obstacle_cleared", "yield_ended"):
            other = data.get("for_robot")
            if kind == "yield_ended" and isinstance(other, str) and other:
                # a wait begun before the rules named the robot, ended as a wait for it
                m.causes.confirm(robot_cause(other))
            cause = m.causes.current
            m.causes.end(cause, _number(data.get("delay_s")) or 0.0)
            if cause == UNCONFIRMED:
                m.causes.unconfirmed_ended(t_s)
            data["cause"] = cause
            return
        if kind == "yield_started":
            other = data.get("for_robot")
            cause = robot_cause(other) if isinstance(other, str) else UNKNOWN
            m.causes.begin(cause, nearest_fixture(self.obstacles.fab_map, r.pose.x, r.pose.y))
            if cause != UNCONFIRMED:
                m.causes.begun_after_release(cause, t_s, RELEASE_TO_WAIT_S)
            data["cause"] = cause
            return
        named = data.get("cause")  # the robot's world knew what it met
        if isinstance(named, str) and named != UNKNOWN:
            m.causes.begin(named, nearest_fixture(self.obstacles.fab_map, r.pose.x, r.pose.y))
            return
        given = data.get("obstacle_id")
        oid = given if isinstance(given, str) else None
        x, y = r.pose.x, r.pose.y
        leg = data.get("leg")
        distance = _number(data.get("distance_m"))
        if isinstance(leg, int) and 1 <= leg <= len(m.plan.legs) and distance is not None:
            heading = m.plan.legs[leg - 1].heading_rad  # the hit lies ahead along the leg
            hx, hy = x + distance * math.cos(heading), y + distance * math.sin(heading)
            oid = oid or self.obstacles.met_at(m.id, hx, hy)
        cause = obstacle_cause(oid) if oid is not None else UNKNOWN
        m.causes.begin(cause, nearest_fixture(self.obstacles.fab_map, x, y))
        data["cause"] = cause

    def _leg_completed(self, m: MissionState, data: dict[str, object]) -> None:
        idx = data.get("index")  # 1-based, as everywhere on the API
        if not isinstance(idx, int) or not 1 <= idx <= len(m.legs):
            return
        leg = m.legs[idx - 1]
        leg.actual_end_s = _number(data.get("actual_end_s"))
        lateness = _number(data.get("lateness_s"))
        leg.lateness_s = None if lateness is None else max(0.0, lateness)
        self.store.submit(lambda conn: missions_db.update_leg_result(conn, leg))

    def _mission_completed(
        self,
        r: RobotState,
        m: MissionState,
        t_s: float,
        when: str,
        data: dict[str, object],
        made_s: float,
    ) -> None:
        final = _number(data.get("final_lateness_s"))
        lateness = max(0.0, final) if final is not None else 0.0
        legs_data = data.get("legs")
        for i, leg_data in enumerate(legs_data if isinstance(legs_data, list) else []):
            if isinstance(leg_data, dict) and i < len(m.legs) and m.legs[i].actual_end_s is None:
                m.legs[i].actual_end_s = _number(leg_data.get("actual_end_s"))
                lat = _number(leg_data.get("lateness_s"))
                m.legs[i].lateness_s = None if lat is None else max(0.0, lat)
        self._alerts(self.alerts.on_completed(r.id, m.id, t_s, when, lateness), made_s)
        self.missions.on_completed(r, m, t_s, lateness)


def _number(value: object) -> float | None:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None
