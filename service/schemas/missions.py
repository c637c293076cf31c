"""/missions and `ontime simulate` files: a mission as posted or read, and as shown."""

from __future__ import annotations

import dataclasses
import time
from datetime import UTC, datetime
from typing import Any, Literal, TypeVar

from pydantic import ConfigDict, Field, ValidationError, field_validator, model_validator

from service.schemas.common import (
    MAX_AHEAD_M,
    MAX_DISTURBANCES,
    MAX_LEG_S,
    MAX_MISSION_DURATION_S,
    MAX_OBSTACLE_M,
    MAX_TIME_S,
    MAX_WAYPOINTS,
    START_AT_HORIZON_DAYS,
    TIME_MIN,
    IsoTime,
    Metres,
    MissionStatus,
    Out,
    Pose,
    PoseIn,
    Radians,
    RobotId,
    Strict,
    ZonedTime,
)
from service.schemas.forecast import FORECAST_EXAMPLE, DispatchPublic, ForecastPublic
from sim.planning import LegProblem, PlanError
from sim.types import Disturbance, MissionSpec, Waypoint
from sim.types import Pose as SimPose


class WaypointIn(Strict):
    x: Metres = Field(description="[m]")
    y: Metres = Field(description="[m]")
    theta: Radians = Field(description="[rad] heading at the waypoint")
    duration_s: float = Field(
        gt=0, le=MAX_LEG_S, description="[s] planned duration of the leg that ends here"
    )


WaypointInT = TypeVar("WaypointInT", bound=WaypointIn)


class DisturbanceIn(Strict):
    """A scripted obstacle that steps in during the mission (at `at_s`, or once the robot
    has come `at_m` along its route), at (`x`, `y`) or `ahead_m` ahead: a scenario replayed
    on this mission's robot. Only this robot meets it (it is shown, and an operator may
    remove it); POST /obstacles puts one that every robot sees."""

    at_s: float = Field(
        ge=0,
        le=MAX_TIME_S,
        description="[s] since the mission started (with at_m: the earliest time, 0 for any)",
    )
    at_m: float | None = Field(
        None,
        ge=0,
        description=(
            "[m] with ahead_m: it steps in once the robot has also come this far along its "
            "route (its legs' lengths summed from the mission's start, at most the route's "
            "length): an obstacle of a place rather than of a moment"
        ),
    )
    width_m: float = Field(gt=0, le=MAX_OBSTACLE_M, description="[m] across the path")
    depth_m: float = Field(gt=0, le=MAX_OBSTACLE_M, description="[m] along the path")
    lifetime_s: float | None = Field(
        None, gt=0, le=MAX_TIME_S, description="[s] from its appearance; null: until removed"
    )
    ahead_m: float | None = Field(None, gt=0, le=MAX_AHEAD_M, description="[m] ahead of the robot")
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
        if self.at_m is not None and self.ahead_m is None:
            raise ValueError(
                "at_m goes with ahead_m (the obstacle steps in ahead_m ahead of the robot once "
                "it has come at_m along its route); one at x and y is already at its place: "
                "give ahead_m, or leave at_m out"
            )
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

    robot_id: RobotId | None = Field(
        None,
        description=(
            "the robot to queue it on; leave it out and ontime chooses the robot (idle or "
            "with a queue) with the lowest predicted lateness, then the lowest P(late) "
            "(without due_at, against one deadline for all: the earliest predicted start "
            "any robot gives, plus the legs' durations): the answer's `dispatch` says "
            "which robots it considered and why"
        ),
    )
    start: PoseIn | None = Field(
        None,
        description=(
            "optional, as in an `ontime simulate` file: it must be the robot's pose (or where "
            "its queue ends), within 0.1 m"
        ),
    )
    waypoints: list[WaypointIn] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    policy: Literal["asap", "deadline"] = Field(
        "asap",
        description=(
            "asap: catch up as early as possible, then follow the plan again; deadline: "
            "end the current leg exactly on time with the lowest peak speed"
        ),
    )
    start_at: IsoTime | None = Field(
        None,
        strict=False,
        description=(
            "ISO 8601 wall time before which the mission does not start (UTC if no zone); "
            f"at most {START_AT_HORIZON_DAYS} days ahead"
        ),
    )
    disturbances: list[DisturbanceIn] = Field(default_factory=list, max_length=MAX_DISTURBANCES)
    due_at: ZonedTime | None = Field(
        None,
        strict=False,
        description=(
            "ISO 8601 wall time with a UTC offset (e.g. 2025-01-02T10:42:00+01:00) by which "
            "the mission must end, as the MES gives it: its deadline. Without it, the "
            "deadline is fixed at submit: the predicted start then plus the legs' durations"
        ),
    )
    if_late: Literal["accept", "reject"] = Field(
        "accept",
        description=(
            "a due_at that cannot be met even at the max limits from the predicted start: "
            "accept the mission (it is flagged at once: a mission_predicted_late alert) "
            "or reject it (422 naming the predicted lateness)"
        ),
    )

    @field_validator("waypoints")
    @classmethod
    def _not_too_long(cls, waypoints: list[WaypointIn]) -> list[WaypointIn]:
        return not_too_long(waypoints)

    @field_validator("due_at")
    @classmethod
    def _zoned_and_bounded(cls, due_at: datetime | None) -> datetime | None:
        if due_at is None:
            return None
        if due_at.tzinfo is None:
            raise ValueError(
                f"due_at {due_at.isoformat()} has no UTC offset: give one, as in "
                f"{due_at.isoformat()}Z (UTC) or {due_at.isoformat()}+01:00"
            )
        latest = datetime.fromtimestamp(time.time() + START_AT_HORIZON_DAYS * 86400.0, UTC)
        try:
            inside = TIME_MIN <= due_at <= latest
        except OverflowError:  # its UTC time is before year 1 or after 9999
            inside = False
        if not inside:
            raise ValueError(
                f"due_at must be from {TIME_MIN.isoformat()} up to {START_AT_HORIZON_DAYS} "
                f"days after now ({latest.isoformat(timespec='seconds')}), got "
                f"{due_at.isoformat()}"
            )
        return due_at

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


def not_too_long(waypoints: list[WaypointInT]) -> list[WaypointInT]:
    """The legs of one mission last at most MAX_MISSION_DURATION_S in all."""
    total_s = sum(w.duration_s for w in waypoints)
    if total_s > MAX_MISSION_DURATION_S:
        raise ValueError(
            f"the legs last {total_s:g} s in all; a mission may last at most "
            f"{MAX_MISSION_DURATION_S:g} s: split it into several missions"
        )
    return waypoints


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


class CausePublic(Out):
    cause: str = Field(
        description=(
            "obstacle:<id>, queue:<mission id> (the wait behind that mission), start (the "
            "robot's own start delay, or a due_at out of reach at submit) or unknown"
        )
    )
    lateness_share_s: float = Field(
        description="[s] its share of the final lateness; the shares sum to lateness_s"
    )
    delay_s: float = Field(description="[s] the delay it caused in all, absorbed or not")
    zone: str | None = Field(
        description="the map zone where it happened: the name of the nearest fixture"
    )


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
    "due_at": None,
    "deadline_s": 180,
    "deadline_at": "2025-01-02T03:07:05.000Z",
    "predicted_start_at": "2025-01-02T03:04:05.000Z",
    "predicted_end_at": "2025-01-02T03:07:05.000Z",
    "margin_start_s": 48.2,
    "margin_s": 48.2,
    "predicted_lateness_s": 0.0,
    "lateness_s": 0.0,
    "causes": [],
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
    due_at: str | None = Field(description="ISO 8601 UTC: the due time given, if any")
    deadline_s: float = Field(
        description="[s] the deadline, since the start (the predicted start while queued)"
    )
    deadline_at: str | None = Field(
        description=(
            "ISO 8601: the deadline, absolute: due_at, or the predicted start at submit "
            "plus the legs' durations; fixed at submit, it never moves"
        )
    )
    predicted_start_at: str | None = Field(
        description="ISO 8601: predicted while queued; the start once started (null if never)"
    )
    predicted_end_at: str | None = Field(
        description="ISO 8601: predicted while queued or running; the end once ended"
    )
    margin_start_s: float = Field(
        description="[s] the margin at the start (predicted while queued)"
    )
    margin_s: float | None = Field(
        description=(
            "[s] deadline − (earliest end at the max limits): predicted from the predicted "
            "start while queued, live while running, final once ended"
        )
    )
    predicted_lateness_s: float | None = Field(
        description=(
            "[s] max(0, −margin_s) while queued or running; the final lateness once completed"
        )
    )
    lateness_s: float | None = Field(
        description=(
            "[s] against the deadline: final once ended (0 when on time); predicted while "
            "running; null while queued (see predicted_lateness_s)"
        )
    )
    causes: list[CausePublic] = Field(
        description=(
            "a completed mission's lateness split by cause (the shares sum to lateness_s); "
            "empty before"
        )
    )
    leg: int | None = Field(None, description="the current leg, from 1")
    t_s: float | None = Field(None, description="[s] sim time since start, latest known")
    created_at: str
    start_at: str | None
    started_at: str | None
    ended_at: str | None
    reason: str | None = Field(description="why it failed, was cancelled or interrupted")


FORECAST_FIELD = Field(
    None,
    description=(
        "P(late) and the lateness quantiles of what remains of the mission (queued: behind "
        "the draws of the missions ahead of it on its robot; running: from where it is), "
        "over the fab's obstacle model; null once it has ended"
    ),
)


class MissionCreated(MissionPublic):
    """The 201 answer: the mission as queued, its forecast at submit, and how its robot was
    chosen (null when the body named it)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    **MISSION_EXAMPLE,
                    "status": "queued",
                    "forecast": FORECAST_EXAMPLE,
                    "dispatch": None,
                }
            ]
        }
    )

    forecast: ForecastPublic | None = FORECAST_FIELD
    dispatch: DispatchPublic | None = Field(
        description="the robots considered and why this one, when the body left robot_id out"
    )


WHAT_IF_EXAMPLE_FIELDS = (
    "robot_id",
    "policy",
    "start",
    "waypoints",
    "disturbances",
    "legs",
    "due_at",
    "deadline_s",
    "deadline_at",
    "predicted_start_at",
    "predicted_end_at",
    "margin_start_s",
    "margin_s",
    "predicted_lateness_s",
    "start_at",
)


class MissionWhatIf(Out):
    """The answer of a dry run: what the 201 would say, with nothing stored or queued."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "dry_run": True,
                    **{k: MISSION_EXAMPLE[k] for k in WHAT_IF_EXAMPLE_FIELDS},
                    "forecast": FORECAST_EXAMPLE,
                    "dispatch": None,
                }
            ]
        }
    )

    dry_run: Literal[True] = Field(True, description="always true: nothing was stored or queued")
    robot_id: str = Field(description="the robot it would be queued on")
    policy: str
    start: Pose = Field(description="where it would start: where the robot's queue ends")
    waypoints: list[dict[str, float]]
    disturbances: list[dict[str, Any]]
    legs: list[LegPublic]
    due_at: str | None
    deadline_s: float = Field(description="[s] the deadline, since its predicted start")
    deadline_at: str | None
    predicted_start_at: str | None
    predicted_end_at: str | None
    margin_start_s: float
    margin_s: float | None
    predicted_lateness_s: float | None
    start_at: str | None
    forecast: ForecastPublic
    dispatch: DispatchPublic | None


WHAT_IF_FIELDS: tuple[str, ...] = tuple(
    f for f in MissionWhatIf.model_fields if f not in ("dry_run", "forecast", "dispatch")
)


class MissionDetail(MissionPublic):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    **MISSION_EXAMPLE,
                    "forecast": FORECAST_EXAMPLE,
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
    forecast: ForecastPublic | None = FORECAST_FIELD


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


# --- `ontime simulate` files ------------------------------------------------------------


class WaypointFileIn(WaypointIn):
    theta: Radians = Field(0.0, description="[rad] heading at the waypoint")


class MissionInFile(Strict):
    """A mission as POST /missions takes it, in an `ontime simulate` file."""

    waypoints: list[WaypointFileIn] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    policy: Literal["asap", "deadline"] = "asap"
    disturbances: list[DisturbanceIn] = Field(default_factory=list, max_length=MAX_DISTURBANCES)

    @field_validator("waypoints")
    @classmethod
    def _not_too_long(cls, waypoints: list[WaypointFileIn]) -> list[WaypointFileIn]:
        return not_too_long(waypoints)


class MissionFile(MissionInFile):
    """An `ontime simulate` file: one mission, from a given start."""

    start: PoseIn


def _where(loc: tuple[int | str, ...]) -> str:
    """('waypoints', 0, 'x') -> 'waypoints[0].x'."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "mission"


def problems_of(exc: ValidationError) -> list[LegProblem]:
    """A file's validation errors as problems naming the field and what to fix."""
    problems = []
    for e in exc.errors():
        where = _where(tuple(e["loc"]))
        msg = str(e["msg"]).removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown field, remove it"
        elif e["type"] in ("model_type", "model_attributes_type", "dict_type"):
            msg = "must be a JSON object"
        problems.append(LegProblem(None, where, f"{where}: {msg}"))
    return problems


def mission_from_dict(data: object) -> MissionSpec:
    """A mission file's JSON as the sim's spec, checked by the API's own models; raises
    PlanError naming every bad field (feasibility is `plan_mission`'s to check)."""
    try:
        m = MissionFile.model_validate(data)
    except ValidationError as exc:
        raise PlanError(problems_of(exc)) from None
    return MissionSpec(
        start=SimPose(m.start.x, m.start.y, m.start.theta),
        waypoints=tuple(Waypoint(w.x, w.y, w.theta, w.duration_s) for w in m.waypoints),
        policy=m.policy,
        disturbances=tuple(Disturbance(**d.model_dump()) for d in m.disturbances),
    )


def mission_to_dict(spec: MissionSpec) -> dict[str, Any]:
    """The JSON shape of `spec` (what `mission_from_dict` reads)."""
    out: dict[str, Any] = {
        "start": {"x": spec.start.x, "y": spec.start.y, "theta": spec.start.theta},
        "waypoints": [dataclasses.asdict(w) for w in spec.waypoints],
        "policy": spec.policy,
        "disturbances": [],
    }
    for d in spec.disturbances:
        item: dict[str, Any] = {
            "at_s": d.at_s,
            "width_m": d.width_m,
            "depth_m": d.depth_m,
            "lifetime_s": d.lifetime_s,
        }
        if d.ahead_m is not None:
            item["ahead_m"] = d.ahead_m
            if d.offset_m:
                item["offset_m"] = d.offset_m
            if d.at_m is not None:
                item["at_m"] = d.at_m
        else:
            item.update({"x": d.x, "y": d.y, "yaw_rad": d.yaw_rad})
        out["disturbances"].append(item)
    return out
