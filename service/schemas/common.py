"""What every resource's models share: strict inputs, the units' bounds, the limits."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, WithJsonSchema

from service.fleet.status import ENDED
from sim import planning
from sim.types import Mode

__all__ = ["Mode"]

# --- bounds ---------------------------------------------------------------------------
# Every time and number the API takes is bounded here, once, so that whatever is derived
# from it (due times, deadlines, ISO times, SQLite integers) stays representable. The
# limits of a mission are one set for POST /missions, POST /obstacles and `ontime
# simulate` files: the sim's own, so that no valid-looking body fails in a later layer.

MAX_WAYPOINTS = planning.MAX_WAYPOINTS
MAX_LEG_S = planning.MAX_LEG_S  # [s] sim: one leg, the planner's own limit
MAX_LEG_DURATION_S = MAX_LEG_S
MAX_OBSTACLE_M = planning.MAX_OBSTACLE_M  # [m] largest side of an obstacle
MAX_AHEAD_M = planning.MAX_AHEAD_M  # [m] farthest "ahead of the robot"
MAX_DISTURBANCES = 100
MAX_TIME_S = 1e6  # [s] latest appearance and longest lifetime of an obstacle
MAX_COORD_M = 1e6  # [m] any coordinate, before the map's own bounds are checked
MAX_MISSION_DURATION_S = 1e6  # [s] sim: all legs of a mission together (about 11.6 days)
START_AT_HORIZON_DAYS = 366  # start_at at most this many days after now
QUEUE_HORIZON_DAYS = 2 * START_AT_HORIZON_DAYS  # a robot's queue ends within this from now
TIME_MIN = datetime(1970, 1, 1, tzinfo=UTC)  # the earliest time the API takes or shows
TIME_MAX = datetime(3000, 1, 1, tzinfo=UTC)  # the latest
TIME_MIN_UNIX = TIME_MIN.timestamp()
TIME_MAX_UNIX = TIME_MAX.timestamp()
MAX_CURSOR_SEQ = 2**63 - 1  # SQLite's largest integer
CURSOR_PATTERN = r"^(0|[1-9][0-9]{0,17})$"  # a page's cursor: a sequence number below 10^18


# A time the API takes: ISO 8601, a year from 1970 to 2999 as written, a real day (29
# February in leap years only), minutes, optional seconds and fraction (up to µs), and a
# UTC offset (optional but in due_at; none means UTC). The schema says it with these
# patterns and the app refuses whatever does not match them (a number, a date alone,
# 24:00): the two say the same.
_YEAR = r"(19[7-9][0-9]|2[0-9]{3})"
_LEAP_YEAR = r"(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)"
_MONTH_DAY = (
    r"((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)"
    r"|02-(0[1-9]|1[0-9]|2[0-8]))"
)
_CLOCK = r"([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?"
_OFFSET = r"(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])"
_DATE_CLOCK = rf"({_YEAR}-{_MONTH_DAY}|{_LEAP_YEAR}-02-29)[T ]{_CLOCK}"
TIME_PATTERN = rf"^{_DATE_CLOCK}{_OFFSET}?$"
ZONED_TIME_PATTERN = rf"^{_DATE_CLOCK}{_OFFSET}$"  # the same, its UTC offset given
_TIME_RE = re.compile(TIME_PATTERN)
_ZONED_TIME_RE = re.compile(ZONED_TIME_PATTERN)
_TIME_ERROR = "must be an ISO 8601 time from year 1970 to 2999, as in 2025-01-02T10:42:00+01:00"


def iso_time_text(value: object) -> object:
    """A time as TIME_PATTERN has it (UTC if no offset), or a ValueError that says what to
    send. A final newline is the one thing `$` lets through: it goes."""
    if not isinstance(value, str) or _TIME_RE.search(value) is None:
        raise ValueError(_TIME_ERROR + " (UTC if no offset)")
    return value.removesuffix("\n")


def zoned_time_text(value: object) -> object:
    """A time as ZONED_TIME_PATTERN has it, or a ValueError that says what to send."""
    if (
        isinstance(value, str)
        and _ZONED_TIME_RE.search(value) is None
        and _TIME_RE.search(value) is not None
    ):
        bare = value.removesuffix("\n")
        raise ValueError(f"{bare} has no UTC offset: give one, as in {bare}Z (UTC) or {bare}+01:00")
    if not isinstance(value, str) or _ZONED_TIME_RE.search(value) is None:
        raise ValueError(_TIME_ERROR)
    return value.removesuffix("\n")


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


def zoned(value: datetime) -> datetime:
    """The time with its zone, UTC if it has none."""
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


ApiTime = Annotated[
    datetime,
    BeforeValidator(iso_time_text),
    AfterValidator(zoned),
    WithJsonSchema({"type": "string", "pattern": TIME_PATTERN}),
]
"""A time in a query (since, until): its year as written lies in [1970, 3000)."""
IsoTime = Annotated[
    datetime,
    BeforeValidator(iso_time_text),
    WithJsonSchema({"type": "string", "pattern": TIME_PATTERN}),
]
"""A time in a body, its offset optional (the model says what no offset means)."""
ZonedTime = Annotated[
    datetime,
    BeforeValidator(zoned_time_text),
    WithJsonSchema({"type": "string", "pattern": ZONED_TIME_PATTERN}),
]
"""A time in a body with its UTC offset."""

MissionStatus = Literal["queued", "running", "completed", "cancelled", "failed", "interrupted"]
"""As the API spells it; the lifecycle is `service.fleet.status.MissionStatus`."""
ENDED_STATUSES: frozenset[str] = frozenset(s.value for s in ENDED)
"""The statuses a mission has once it is over (the lifecycle's ends)."""
AlertType = Literal[
    "margin_negative",
    "margin_recovered",
    "mission_late",
    "mission_completed",
    "worker_failed",
    "mission_predicted_late",
    "robot_stuck",
    "vehicle_offline",
    "vehicle_stale",
    "vehicle_error",
    "vehicle_resumed",
]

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
    """An input model: unknown fields, non-finite numbers and a value of another JSON type
    (a number as a string or a boolean, say) are rejected with a 422; a time field says
    `strict=False` (it comes as a string)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class Out(BaseModel):
    model_config = ConfigDict(allow_inf_nan=True)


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


class Problem(Out):
    """The body of a 4xx other than 422: one sentence saying what is wrong."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"detail": "There is no robot 'amr-9'."}]}
    )

    detail: str
