"""Typed records of the history's tables: a row becomes a record here, JSON parsed once."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from service.fleet.status import MissionStatus
from service.messages import AlertMsg
from service.store.db import Row, Value, dumps, loads
from service.vda5050.ids import VehicleId
from service.webhooks.state import DeliveryState
from sim.types import Disturbance, Pose, Waypoint

if TYPE_CHECKING:
    from sim.planning import LegPlan


def pose_json(p: Pose) -> dict[str, float]:
    return {"x": p.x, "y": p.y, "theta": p.theta}


def disturbance_json(d: Disturbance) -> dict[str, float]:
    """As the API shows it: every field that is set."""
    return {k: v for k, v in dataclasses.asdict(d).items() if v is not None}


def _pose(text: str) -> Pose:
    d = loads(text)
    return Pose(float(d["x"]), float(d["y"]), float(d.get("theta", 0.0)))


@dataclass(frozen=True, slots=True)
class CauseShare:
    """One cause of a finished mission's lateness: its share of the final lateness (the
    shares sum to it), the delay it caused in all (part of it may have been absorbed), and
    the map zone (the fixture nearest to where it happened)."""

    cause: str  # obstacle:<id> | queue:<mission id> | start | unknown
    lateness_share_s: float
    delay_s: float
    zone: str | None = None

    def json(self) -> dict[str, object]:
        return {
            "cause": self.cause,
            "lateness_share_s": self.lateness_share_s,
            "delay_s": self.delay_s,
            "zone": self.zone,
        }

    @classmethod
    def of_json(cls, d: dict[str, Any]) -> CauseShare:
        zone = d.get("zone")
        return cls(
            str(d["cause"]),
            float(d["lateness_share_s"]),
            float(d.get("delay_s") or 0.0),
            None if zone is None else str(zone),
        )


@dataclass(slots=True)
class MissionRecord:
    """A row of `missions` (its `seq` aside): a mission as the history keeps it."""

    id: str
    robot_id: str
    status: MissionStatus
    policy: str
    start: Pose
    waypoints: tuple[Waypoint, ...]
    disturbances: tuple[Disturbance, ...]
    deadline_s: float  # [s] the deadline, since its start (its predicted start while queued)
    margin_start_s: float
    speed: float  # sim seconds per wall second when it was created
    created_at: str
    created_unix: float
    margin_s: float | None = None
    lateness_s: float | None = None
    leg: int | None = None
    t_s: float | None = None
    start_at: str | None = None
    expected_start_unix: float | None = None
    started_at: str | None = None
    started_unix: float | None = None
    ended_at: str | None = None
    ended_unix: float | None = None
    last_seen_at: str | None = None
    reason: str | None = None
    idempotency_key: str | None = None
    body_hash: str | None = None
    due_at: str | None = None  # as the MES gave it, in UTC
    deadline_unix: float | None = None  # [s] fixed at submit; None only in rows before it
    submitted_start_unix: float | None = None  # [s] its predicted start when submitted
    submitted_margin_s: float | None = None  # [s] its predicted margin when submitted
    predicted_end_unix: float | None = None
    predicted_lateness_s: float | None = None
    causes: tuple[CauseShare, ...] = ()

    def column(self, name: str) -> Value:
        """The value of column `name`, as stored."""
        if name == "start":
            return dumps(pose_json(self.start))
        if name == "waypoints":
            return dumps([dataclasses.asdict(w) for w in self.waypoints])
        if name == "disturbances":
            return dumps([disturbance_json(d) for d in self.disturbances])
        if name == "causes":
            return dumps([c.json() for c in self.causes])
        value: Value = getattr(self, name)
        return value

    @classmethod
    def from_row(cls, row: Row) -> MissionRecord:
        values = {f: row[COLUMN_OF.get(f, f)] for f in MISSION_FIELDS}
        values["status"] = MissionStatus(row["status"])
        values["start"] = _pose(row["start_json"])
        values["waypoints"] = tuple(Waypoint(**w) for w in loads(row["waypoints_json"]))
        values["disturbances"] = tuple(Disturbance(**d) for d in loads(row["disturbances_json"]))
        values["causes"] = tuple(CauseShare.of_json(c) for c in loads(row["causes_json"]) or [])
        return cls(**values)


MISSION_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(MissionRecord))
COLUMN_OF = {
    "start": "start_json",
    "waypoints": "waypoints_json",
    "disturbances": "disturbances_json",
    "causes": "causes_json",
}


@dataclass(slots=True)
class LegRecord:
    """A row of `legs`: one leg as planned, and how it went."""

    mission_id: str
    idx: int  # from 1
    start: Pose
    end: Pose
    duration_s: float
    distance_m: float
    t_min_s: float
    t_min_max_s: float
    planned_start_s: float
    planned_end_s: float
    actual_end_s: float | None = None
    lateness_s: float | None = None

    @classmethod
    def of_plan(cls, mission_id: str, leg: LegPlan) -> LegRecord:
        return cls(
            mission_id=mission_id,
            idx=leg.index,
            start=leg.start,
            end=Pose(leg.end.x, leg.end.y, leg.end.theta),
            duration_s=leg.duration_s,
            distance_m=leg.distance_m,
            t_min_s=leg.t_min_s,
            t_min_max_s=leg.t_min_max_s,
            planned_start_s=leg.planned_start_s,
            planned_end_s=leg.planned_end_s,
        )

    def row(self) -> tuple[Value, ...]:
        return (
            self.mission_id,
            self.idx,
            dumps(pose_json(self.start)),
            dumps(pose_json(self.end)),
            self.duration_s,
            self.distance_m,
            self.t_min_s,
            self.t_min_max_s,
            self.planned_start_s,
            self.planned_end_s,
            self.actual_end_s,
            self.lateness_s,
        )

    @classmethod
    def from_row(cls, row: Row) -> LegRecord:
        return cls(
            mission_id=row["mission_id"],
            idx=row["idx"],
            start=_pose(row["start_json"]),
            end=_pose(row["end_json"]),
            duration_s=row["duration_s"],
            distance_m=row["distance_m"],
            t_min_s=row["t_min_s"],
            t_min_max_s=row["t_min_max_s"],
            planned_start_s=row["planned_start_s"],
            planned_end_s=row["planned_end_s"],
            actual_end_s=row["actual_end_s"],
            lateness_s=row["lateness_s"],
        )


LEG_COLUMNS = (
    "mission_id, idx, start_json, end_json, duration_s, distance_m, t_min_s, t_min_max_s, "
    "planned_start_s, planned_end_s, actual_end_s, lateness_s"
)


@dataclass(frozen=True, slots=True)
class EventRecord:
    """A row of `events`: something a robot's navigator or the service noted."""

    mission_id: str | None
    robot_id: str
    t_s: float | None
    time: str
    kind: str
    data: dict[str, object] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class TelemetryRecord:
    """A row of `telemetry`: one history sample of a robot."""

    mission_id: str | None
    robot_id: str
    t_s: float | None
    time: str
    unix: float
    x: float
    y: float
    theta: float
    speed_mps: float
    mode: str
    leg: int | None
    margin_s: float | None
    lateness_s: float | None
    v_ref_mps: float | None = None


@dataclass(frozen=True, slots=True)
class DeliveryRecord:
    """A row of `deliveries`: one alert to one webhook, and how its delivery goes."""

    id: str  # the X-Ontime-Delivery header: the same on every attempt
    alert_id: int
    webhook: str  # the webhook's key (a digest of its URL)
    host: str
    robot_id: str
    state: DeliveryState
    attempts: int
    last_error: str | None  # of the last failed attempt
    last_attempt_at: str | None
    delivered_at: str | None
    given_up_reason: str | None

    @classmethod
    def from_row(cls, row: Row) -> DeliveryRecord:
        return cls(
            id=row["id"],
            alert_id=row["alert_id"],
            webhook=row["webhook"],
            host=row["host"],
            robot_id=row["robot_id"],
            state=DeliveryState(row["state"]),
            attempts=row["attempts"],
            last_error=row["last_error"],
            last_attempt_at=row["last_attempt_at"],
            delivered_at=row["delivered_at"],
            given_up_reason=row["given_up_reason"],
        )


DELIVERY_COLUMNS = (
    "id, alert_id, webhook, host, robot_id, state, attempts, last_error, last_attempt_at, "
    "delivered_at, given_up_reason"
)


@dataclass(frozen=True, slots=True)
class StoredAlert:
    """A row of `alerts`: an alert as it went out, its id, and its deliveries to webhooks."""

    id: int
    alert: AlertMsg
    deliveries: tuple[DeliveryRecord, ...] = ()

    @classmethod
    def from_row(cls, row: Row, deliveries: tuple[DeliveryRecord, ...] = ()) -> StoredAlert:
        """From a row of ALERT_COLUMNS."""
        return cls(
            row["id"],
            AlertMsg(
                type=row["type"],
                robot_id=row["robot_id"],
                mission_id=row["mission_id"],
                t_s=row["t_s"],
                time=row["time"],
                margin_s=row["margin_s"],
                predicted_lateness_s=row["predicted_lateness_s"],
                message=row["message"],
                waiting_for=row["waiting_for"],
                mode=row["mode"],
                still_s=row["still_s"],
                x=row["x"],
                y=row["y"],
            ),
            deliveries,
        )


ALERT_COLUMNS = (
    "id, type, robot_id, mission_id, t_s, time, margin_s, predicted_lateness_s, message, "
    "waiting_for, mode, still_s, x, y"
)


@dataclass(frozen=True, slots=True)
class DueDelivery:
    """A robot's next delivery to a webhook (its oldest pending one), with its alert."""

    delivery: DeliveryRecord
    alert: StoredAlert


@dataclass(frozen=True, slots=True)
class RobotRecord:
    """A row of `robots` that has not been removed."""

    id: str
    pose: Pose
    created_at: str
    vehicle: VehicleId | None = None  # a VDA 5050 vehicle (None: a simulated robot)


@dataclass(frozen=True, slots=True)
class EndedMission:
    """What the lateness report reads of an ended mission."""

    id: str
    robot_id: str
    status: MissionStatus
    lateness_s: float | None
    causes: tuple[CauseShare, ...] = ()


@dataclass(frozen=True, slots=True)
class ObstacleDelay:
    """An `obstacle_cleared` event of an ended mission: its action and the delay it cost."""

    robot_id: str
    action: str
    delay_s: float


@dataclass(frozen=True, slots=True)
class CompletedRoute:
    """What the obstacle model learns from one completed mission."""

    points: tuple[tuple[float, float], ...]  # [m] its start, then each waypoint
    events: tuple[EventRecord, ...]  # its obstacle events, in order
    mission_id: str | None = None  # its row (None: not a stored mission)
