"""/missions: a mission as shown (its legs, causes and events), as its 201 and a dry run
answer it, in detail and by the page."""

from __future__ import annotations

from typing import Literal

from pydantic import ConfigDict, Field

from service.jsontypes import JSONObject
from service.schemas.common import MissionStatus, Out, Pose
from service.schemas.forecast import FORECAST_EXAMPLE, DispatchPublic, ForecastPublic
from service.schemas.missioncreate import MISSION_CREATE_EXAMPLE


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
    data: dict[str, object]


LEG_EXAMPLE: JSONObject = {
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
MISSION_EXAMPLE: JSONObject = {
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
    disturbances: list[dict[str, object]]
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
    disturbances: list[dict[str, object]]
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
