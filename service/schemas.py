"""The API's pydantic models: what comes in (validated once, here) and what goes out."""

from __future__ import annotations

import time
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

from sim.planning import MAX_LEG_S

MissionStatus = Literal["queued", "running", "completed", "cancelled", "failed", "interrupted"]
ENDED_STATUSES: frozenset[str] = frozenset({"completed", "cancelled", "failed", "interrupted"})
Mode = Literal["idle", "following", "recovering", "stopping", "waiting", "bypassing", "done"]
AlertType = Literal[
    "margin_negative", "margin_recovered", "mission_late", "mission_completed", "worker_failed"
]

# --- bounds ---------------------------------------------------------------------------
# Every time and number the API takes is bounded here, once, so that whatever is derived
# from it (due times, deadlines, ISO times, SQLite integers) stays representable.

MAX_COORD_M = 1e6  # [m] any coordinate, before the map's own bounds are checked
MAX_LEG_DURATION_S = MAX_LEG_S  # [s] sim: one leg, the planner's own limit
MAX_MISSION_DURATION_S = 1e6  # [s] sim: all legs of a mission together (about 11.6 days)
START_AT_HORIZON_DAYS = 366  # start_at at most this many days after now
QUEUE_HORIZON_DAYS = 2 * START_AT_HORIZON_DAYS  # a robot's queue ends within this from now
TIME_MIN = datetime(1970, 1, 1, tzinfo=UTC)  # the earliest time the API takes or shows
TIME_MAX = datetime(3000, 1, 1, tzinfo=UTC)  # the latest
TIME_MIN_UNIX = TIME_MIN.timestamp()
TIME_MAX_UNIX = TIME_MAX.timestamp()
MAX_CURSOR_SEQ = 2**63 - 1  # SQLite's largest integer


def within_time_bounds(value: datetime) -> datetime:
    """The time, zoned (UTC if it has no zone), if it lies in [TIME_MIN, TIME_MAX)."""
    if value.tzinfo is None:
        value = value.replace(tzinfo=UTC)
    try:
        inside = TIME_MIN <= value < TIME_MAX
    except OverflowError:  # its UTC time is before year 1 or after 9999
        inside = False
    if not inside:
        raise ValueError(
            f"must be from {TIME_MIN.isoformat()} up to (not including) "
            f"{TIME_MAX.isoformat()}, got {value.isoformat()}"
        )
    return value


ApiTime = Annotated[datetime, AfterValidator(within_time_bounds)]
Metres = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M)]
Radians = Annotated[float, Field(ge=-1e3, le=1e3)]
RobotId = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
        description="Letters, digits, `_`, `.` and `-`, starting with a letter or digit.",
        examples=["amr-1"],
    ),
]


class Strict(BaseModel):
    """An input model: unknown fields and non-finite numbers are rejected with a 422."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Out(BaseModel):
    model_config = ConfigDict(allow_inf_nan=True)


# --- robots -------------------------------------------------------------------------


class PoseIn(Strict):
    x: Metres = Field(description="[m] world frame")
    y: Metres = Field(description="[m] world frame")
    theta: Radians = Field(0.0, description="[rad] heading of the robot's x axis")


class Pose(Out):
    x: float = Field(description="[m]")
    y: float = Field(description="[m]")
    theta: float = Field(description="[rad]")


class Velocity(Out):
    """VDA 5050 naming, world frame."""

    vx: float = Field(description="[m/s]")
    vy: float = Field(description="[m/s]")
    omega: float = Field(description="[rad/s]")


class RobotCreate(Strict):
    model_config = ConfigDict(
        json_schema_extra={"examples": [{"id": "amr-1", "pose": {"x": 0, "y": 0, "theta": 0}}]}
    )

    id: RobotId
    pose: PoseIn


ROBOT_EXAMPLE: dict[str, Any] = {
    "id": "amr-1",
    "pose": {"x": 12.31, "y": 12.02, "theta": 0.0},
    "velocity": {"vx": 0.92, "vy": 0.9, "omega": 0.0},
    "speed_mps": 1.29,
    "v_ref_mps": 1.3,
    "mode": "following",
    "mission_id": "m-3f2a9c1b7d40",
    "leg": 1,
    "t_s": 17.5,
    "margin_s": 11.2,
    "lateness_s": 0.0,
    "worker": 0,
}


class RobotPublic(Out):
    model_config = ConfigDict(json_schema_extra={"examples": [ROBOT_EXAMPLE]})

    id: str
    pose: Pose
    velocity: Velocity
    speed_mps: float = Field(description="[m/s] estimated ground speed")
    v_ref_mps: float | None = Field(None, description="[m/s] reference speed of the profile")
    mode: Mode
    mission_id: str | None = Field(description="the running mission, if any")
    leg: int | None = Field(None, description="the current leg, from 1")
    t_s: float | None = Field(None, description="[s] sim time since the mission started")
    margin_s: float | None = Field(
        None, description="[s] compensable-delay margin: delay it can still absorb"
    )
    lateness_s: float | None = Field(None, description="[s] current lateness behind the plan")
    worker: int = Field(description="index of the worker process that runs it")


# --- missions -----------------------------------------------------------------------


class WaypointIn(Strict):
    x: Metres = Field(description="[m]")
    y: Metres = Field(description="[m]")
    theta: Radians = Field(description="[rad] heading at the waypoint")
    duration_s: float = Field(
        gt=0, le=MAX_LEG_DURATION_S, description="[s] planned duration of the leg that ends here"
    )


class DisturbanceIn(Strict):
    """A scripted obstacle that steps in during the mission, at (`x`, `y`) or `ahead_m`
    ahead: a scenario replayed on this mission's robot. Only this robot meets it (it is
    shown, and an operator may remove it); POST /obstacles puts one that every robot sees."""

    at_s: float = Field(ge=0, le=1e6, description="[s] since the mission started")
    width_m: float = Field(gt=0, le=100, description="[m] across the path")
    depth_m: float = Field(gt=0, le=100, description="[m] along the path")
    lifetime_s: float | None = Field(
        None, gt=0, le=1e6, description="[s] from its appearance; null: until removed"
    )
    ahead_m: float | None = Field(None, gt=0, le=1000, description="[m] ahead of the robot")
    offset_m: float = Field(0.0, ge=-100, le=100, description="[m] to the left of the path")
    x: Metres | None = None
    y: Metres | None = None
    yaw_rad: Radians = 0.0

    @model_validator(mode="after")
    def _placed(self) -> DisturbanceIn:
        if self.ahead_m is None and (self.x is None or self.y is None):
            raise ValueError("a disturbance needs either ahead_m, or both x and y")
        if self.ahead_m is not None and (self.x is not None or self.y is not None):
            raise ValueError("a disturbance takes ahead_m or x and y, not both")
        return self


MISSION_CREATE_EXAMPLE: dict[str, Any] = {
    "robot_id": "amr-1",
    "waypoints": [
        {"x": 50, "y": 50, "theta": 0, "duration_s": 60},
        {"x": 90, "y": 0, "theta": 0, "duration_s": 60},
        {"x": 150, "y": 1, "theta": 0, "duration_s": 60},
    ],
    "policy": "asap",
    "disturbances": [{"at_s": 20, "ahead_m": 3, "width_m": 1, "depth_m": 0.5, "lifetime_s": 8}],
}


class MissionCreate(Strict):
    """A transport mission; it starts from the robot's pose (or where its queue ends)."""

    model_config = ConfigDict(json_schema_extra={"examples": [MISSION_CREATE_EXAMPLE]})

    robot_id: RobotId
    start: PoseIn | None = Field(
        None,
        description=(
            "optional, as in an `ontime simulate` file: it must be the robot's pose (or where "
            "its queue ends), within 0.1 m"
        ),
    )
    waypoints: list[WaypointIn] = Field(min_length=1, max_length=1000)
    policy: Literal["asap", "deadline"] = Field(
        "asap",
        description=(
            "asap: catch up as early as possible, then follow the plan again; deadline: "
            "end the current leg exactly on time with the lowest peak speed"
        ),
    )
    start_at: datetime | None = Field(
        None,
        description=(
            "ISO 8601 wall time before which the mission does not start (UTC if no zone); "
            f"at most {START_AT_HORIZON_DAYS} days ahead"
        ),
    )
    disturbances: list[DisturbanceIn] = Field(default_factory=list, max_length=100)

    @field_validator("waypoints")
    @classmethod
    def _not_too_long(cls, waypoints: list[WaypointIn]) -> list[WaypointIn]:
        total_s = sum(w.duration_s for w in waypoints)
        if total_s > MAX_MISSION_DURATION_S:
            raise ValueError(
                f"the legs last {total_s:g} s in all; a mission may last at most "
                f"{MAX_MISSION_DURATION_S:g} s: split it into several missions"
            )
        return waypoints

    @field_validator("start_at")
    @classmethod
    def _within_horizon(cls, start_at: datetime | None) -> datetime | None:
        if start_at is None:
            return None
        if start_at.tzinfo is None:
            start_at = start_at.replace(tzinfo=UTC)
        latest = datetime.fromtimestamp(time.time() + START_AT_HORIZON_DAYS * 86400.0, UTC)
        try:
            inside = TIME_MIN <= start_at <= latest
        except OverflowError:  # its UTC time is before year 1 or after 9999
            inside = False
        if not inside:
            raise ValueError(
                f"start_at must be from {TIME_MIN.isoformat()} up to {START_AT_HORIZON_DAYS} "
                f"days after now ({latest.isoformat(timespec='seconds')}), got "
                f"{start_at.isoformat()}"
            )
        return start_at


class LegPublic(Out):
    index: int = Field(description="from 1: leg i ends at waypoints[i - 1]")
    start: Pose
    end: Pose
    duration_s: float = Field(description="[s] planned")
    distance_m: float
    t_min_s: float = Field(description="[s] minimum time at the recommended limits")
    t_min_max_s: float = Field(description="[s] minimum time at the max limits")
    planned_start_s: float = Field(description="[s] since mission start")
    planned_end_s: float
    planned_start_at: str | None = Field(description="ISO 8601 (estimated while queued)")
    planned_end_at: str | None
    actual_end_s: float | None = None
    actual_end_at: str | None = None
    lateness_s: float | None = Field(None, description="[s] actual minus planned end, >= 0")


class EventPublic(Out):
    t_s: float | None = Field(description="[s] since mission start")
    time: str
    kind: str
    data: dict[str, Any]


LEG_EXAMPLE: dict[str, Any] = {
    "index": 1,
    "start": {"x": 0, "y": 0, "theta": 0},
    "end": {"x": 50, "y": 50, "theta": 0},
    "duration_s": 60,
    "distance_m": 70.71,
    "t_min_s": 55.88,
    "t_min_max_s": 40.1,
    "planned_start_s": 0,
    "planned_end_s": 60,
    "planned_start_at": "2025-01-02T03:04:05.000Z",
    "planned_end_at": "2025-01-02T03:05:05.000Z",
    "actual_end_s": None,
    "actual_end_at": None,
    "lateness_s": None,
}
MISSION_EXAMPLE: dict[str, Any] = {
    "id": "m-3f2a9c1b7d40",
    "robot_id": "amr-1",
    "status": "running",
    "policy": "asap",
    "start": {"x": 0, "y": 0, "theta": 0},
    "waypoints": MISSION_CREATE_EXAMPLE["waypoints"],
    "disturbances": MISSION_CREATE_EXAMPLE["disturbances"],
    "legs": [LEG_EXAMPLE],
    "deadline_s": 180,
    "deadline_at": "2025-01-02T03:07:05.000Z",
    "margin_start_s": 48.2,
    "margin_s": 48.2,
    "lateness_s": 0.0,
    "leg": 1,
    "t_s": 0.0,
    "created_at": "2025-01-02T03:04:05.000Z",
    "start_at": None,
    "started_at": "2025-01-02T03:04:05.000Z",
    "ended_at": None,
    "reason": None,
}


class MissionPublic(Out):
    model_config = ConfigDict(json_schema_extra={"examples": [MISSION_EXAMPLE]})

    id: str
    robot_id: str
    status: MissionStatus
    policy: str
    start: Pose
    waypoints: list[dict[str, float]]
    disturbances: list[dict[str, Any]]
    legs: list[LegPublic]
    deadline_s: float = Field(description="[s] planned end of the last leg, since start")
    deadline_at: str | None = Field(description="ISO 8601 (estimated while queued)")
    margin_start_s: float = Field(description="[s] the margin at the start")
    margin_s: float | None = Field(description="[s] the live margin (final once ended)")
    lateness_s: float | None = Field(
        description="[s] final lateness once ended (0 when on time); predicted while running"
    )
    leg: int | None = Field(None, description="the current leg, from 1")
    t_s: float | None = Field(None, description="[s] sim time since start, latest known")
    created_at: str
    start_at: str | None
    started_at: str | None
    ended_at: str | None
    reason: str | None = Field(description="why it failed, was cancelled or interrupted")


class MissionDetail(MissionPublic):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    **MISSION_EXAMPLE,
                    "events": [
                        {
                            "t_s": 21.3,
                            "time": "2025-01-02T03:04:26.300Z",
                            "kind": "obstacle_action",
                            "data": {"leg": 1, "action": "bypass_left"},
                        }
                    ],
                }
            ]
        }
    )
    events: list[EventPublic]


class MissionPage(Out):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"missions": [MISSION_EXAMPLE], "next_cursor": None, "skipped": 0}]
        }
    )

    missions: list[MissionPublic]
    next_cursor: str | None = Field(description="pass as `cursor` for the next page")
    skipped: int = Field(
        0,
        description=(
            "stored missions of this page that could not be shown (each is logged); "
            "0 unless the database holds a row this version cannot read"
        ),
    )


# --- obstacles ----------------------------------------------------------------------


class ObstacleCreate(Strict):
    """At (`x`, `y`), or `ahead_m` ahead of robot `robot_id` on its path."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"robot_id": "amr-1", "ahead_m": 3, "width_m": 1, "depth_m": 0.5},
                {"x": 20, "y": 20, "width_m": 1, "depth_m": 1, "lifetime_s": 30},
            ]
        }
    )

    x: Metres | None = None
    y: Metres | None = None
    yaw: Radians = Field(0.0, description="[rad] orientation of its depth axis")
    robot_id: RobotId | None = None
    ahead_m: float | None = Field(None, gt=0, le=1000, description="[m] ahead of the robot")
    offset_m: float = Field(0.0, ge=-100, le=100, description="[m] to the left of the path")
    width_m: float = Field(1.0, gt=0, le=100, description="[m] across the path")
    depth_m: float = Field(0.5, gt=0, le=100, description="[m] along the path")
    lifetime_s: float | None = Field(None, gt=0, le=1e6, description="[s]; null: until removed")

    @model_validator(mode="after")
    def _placed(self) -> ObstacleCreate:
        by_robot = self.robot_id is not None or self.ahead_m is not None
        at_point = self.x is not None or self.y is not None
        if by_robot and at_point:
            raise ValueError("an obstacle takes x and y, or robot_id and ahead_m, not both")
        if by_robot and (self.robot_id is None or self.ahead_m is None):
            raise ValueError("an obstacle ahead of a robot needs both robot_id and ahead_m")
        if not by_robot and (self.x is None or self.y is None):
            raise ValueError("an obstacle needs x and y, or robot_id and ahead_m")
        return self


OBSTACLE_EXAMPLE: dict[str, Any] = {
    "id": "o-1a2b3c4d",
    "x": 20.0,
    "y": 20.0,
    "yaw": 0.7854,
    "width_m": 1.0,
    "depth_m": 0.5,
    "lifetime_s": None,
    "appeared_at": "2025-01-02T03:04:05.000Z",
    "robot_id": "amr-1",
}


class ObstaclePublic(Out):
    model_config = ConfigDict(json_schema_extra={"examples": [OBSTACLE_EXAMPLE]})

    id: str
    x: float
    y: float
    yaw: float
    width_m: float
    depth_m: float
    lifetime_s: float | None
    appeared_at: str
    robot_id: str | None = Field(None, description="the robot it was dropped ahead of")


# --- history, health, errors --------------------------------------------------------


class RobotLateness(Out):
    robot_id: str
    missions: int = Field(description="missions that ended in the window")
    completed: int
    on_time: int
    late: int
    mean_lateness_s: float | None
    p95_lateness_s: float | None
    max_lateness_s: float | None
    delay_by_cause_s: dict[str, float] = Field(
        description="[s] total delay caused by obstacles, by the action taken (bypass, wait)"
    )


class LatenessReport(Out):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "since": None,
                    "until": None,
                    "robots": [
                        {
                            "robot_id": "amr-1",
                            "missions": 4,
                            "completed": 4,
                            "on_time": 2,
                            "late": 2,
                            "mean_lateness_s": 6.9,
                            "p95_lateness_s": 19.1,
                            "max_lateness_s": 19.8,
                            "delay_by_cause_s": {"bypass": 9.3, "wait": 21.0},
                        }
                    ],
                }
            ]
        }
    )

    since: str | None
    until: str | None
    robots: list[RobotLateness]


class WorkerHealth(Out):
    index: int
    pid: int | None
    alive: bool
    restarts: int
    robots: list[str]
    steps: int = Field(description="control periods stepped since the worker started")
    late_steps: int = Field(description="control periods stepped more than one period late")


class Health(Out):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "status": "ok",
                    "world_t_s": 1234.5,
                    "speed": 1.0,
                    "map": "paper",
                    "robots": 3,
                    "dashboard_port": 8080,
                    "workers": [
                        {
                            "index": 0,
                            "pid": 4242,
                            "alive": True,
                            "restarts": 0,
                            "robots": ["amr-1"],
                            "steps": 123400,
                            "late_steps": 3,
                        }
                    ],
                }
            ]
        }
    )

    status: Literal["ok", "degraded"]
    world_t_s: float = Field(description="[s] world sim time since the service started")
    speed: float
    map: str
    robots: int
    dashboard_port: int | None
    workers: list[WorkerHealth]


class Problem(Out):
    """The body of a 4xx other than 422: one sentence saying what is wrong."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"detail": "There is no robot 'amr-9'."}]}
    )

    detail: str
