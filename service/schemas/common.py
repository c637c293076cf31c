"""What every resource's models share: strict inputs, the units' bounds, the limits."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from sim import planning
from sim.types import Mode

__all__ = ["Mode"]

# The limits of a mission, one set for POST /missions, POST /obstacles and `ontime
# simulate` files: the sim's own, so that no valid-looking body fails in a later layer.
MAX_WAYPOINTS = planning.MAX_WAYPOINTS
MAX_LEG_S = planning.MAX_LEG_S  # [s] longest planned leg
MAX_OBSTACLE_M = planning.MAX_OBSTACLE_M  # [m] largest side of an obstacle
MAX_AHEAD_M = planning.MAX_AHEAD_M  # [m] farthest "ahead of the robot"
MAX_DISTURBANCES = 100
MAX_TIME_S = 1e6  # [s] latest appearance and longest lifetime of an obstacle

MissionStatus = Literal["queued", "running", "completed", "cancelled", "failed", "interrupted"]
"""As the API spells it; the lifecycle is `service.fleet.status.MissionStatus`."""
AlertType = Literal[
    "margin_negative", "margin_recovered", "mission_late", "mission_completed", "worker_failed"
]

Metres = Annotated[float, Field(ge=-1e6, le=1e6)]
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
