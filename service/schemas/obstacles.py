"""/obstacles: an obstacle as posted (at a point, or ahead of a robot) and as shown."""

from __future__ import annotations

from pydantic import ConfigDict, Field, model_validator

from service.jsontypes import JSONObject
from service.schemas.common import (
    MAX_AHEAD_M,
    MAX_OBSTACLE_M,
    MAX_TIME_S,
    Metres,
    Out,
    Radians,
    RobotId,
    Strict,
)

MIN_LIFETIME_S = 1.0  # [s] the shortest lifetime of an obstacle placed through the API


class ObstacleCreate(Strict):
    """At (`x`, `y`), or `ahead_m` ahead of robot `robot_id` on its path."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"robot_id": "amr-1", "ahead_m": 3, "width_m": 1, "depth_m": 0.5},
                {"x": 20, "y": 20, "width_m": 1, "depth_m": 1, "lifetime_s": 30},
            ],
            # what `_placed` checks: x and y, or robot_id and ahead_m (absent or null is none)
            "oneOf": [
                {
                    "title": "At a point",
                    "required": ["x", "y"],
                    "properties": {
                        "x": {"type": "number"},
                        "y": {"type": "number"},
                        "robot_id": {"type": "null"},
                        "ahead_m": {"type": "null"},
                    },
                },
                {
                    "title": "Ahead of a robot",
                    "required": ["robot_id", "ahead_m"],
                    "properties": {
                        "robot_id": {"type": "string"},
                        "ahead_m": {"type": "number"},
                        "x": {"type": "null"},
                        "y": {"type": "null"},
                    },
                },
            ],
        }
    )

    x: Metres | None = None
    y: Metres | None = None
    yaw: Radians = Field(0.0, description="[rad] orientation of its depth axis")
    robot_id: RobotId | None = None
    ahead_m: float | None = Field(None, gt=0, le=MAX_AHEAD_M, description="[m] ahead of the robot")
    offset_m: float = Field(0.0, ge=-100, le=100, description="[m] to the left of the path")
    width_m: float = Field(1.0, gt=0, le=MAX_OBSTACLE_M, description="[m] across the path")
    depth_m: float = Field(0.5, gt=0, le=MAX_OBSTACLE_M, description="[m] along the path")
    lifetime_s: float | None = Field(
        None,
        ge=MIN_LIFETIME_S,
        le=MAX_TIME_S,
        description=f"[s], at least {MIN_LIFETIME_S:g} (one there for less is gone before a "
        "robot could do anything about it); null: until removed",
    )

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


OBSTACLE_EXAMPLE: JSONObject = {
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
