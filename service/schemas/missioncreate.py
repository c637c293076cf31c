"""POST /missions: a mission as posted (its waypoints, scripted disturbances, policy, start
and due times), validated once here."""

from __future__ import annotations

import time
from datetime import UTC, datetime
from typing import Literal, TypeVar

from pydantic import ConfigDict, Field, field_validator, model_validator

from service.jsontypes import JSONObject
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
    PoseIn,
    Radians,
    RobotId,
    Strict,
    ZonedTime,
)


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


MISSION_CREATE_EXAMPLE: JSONObject = {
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
        return _within_horizon("due_at", due_at)

    @field_validator("start_at")
    @classmethod
    def _within_horizon(cls, start_at: datetime | None) -> datetime | None:
        if start_at is None:
            return None
        if start_at.tzinfo is None:
            start_at = start_at.replace(tzinfo=UTC)
        return _within_horizon("start_at", start_at)


def not_too_long(waypoints: list[WaypointInT]) -> list[WaypointInT]:
    """The legs of one mission last at most MAX_MISSION_DURATION_S in all."""
    total_s = sum(w.duration_s for w in waypoints)
    if total_s > MAX_MISSION_DURATION_S:
        raise ValueError(
            f"the legs last {total_s:g} s in all; a mission may last at most "
            f"{MAX_MISSION_DURATION_S:g} s: split it into several missions"
        )
    return waypoints


def _within_horizon(name: str, value: datetime) -> datetime:
    """`value` (zoned) if it lies from TIME_MIN up to START_AT_HORIZON_DAYS after now; else
    the error that says so, naming the field `name`."""
    latest = datetime.fromtimestamp(time.time() + START_AT_HORIZON_DAYS * 86400.0, UTC)
    try:
        inside = TIME_MIN <= value <= latest
    except OverflowError:  # its UTC time is before year 1 or after 9999
        inside = False
    if not inside:
        raise ValueError(
            f"{name} must be from {TIME_MIN.isoformat()} up to {START_AT_HORIZON_DAYS} "
            f"days after now ({latest.isoformat(timespec='seconds')}), got {value.isoformat()}"
        )
    return value
