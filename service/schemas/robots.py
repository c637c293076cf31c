"""/robots: a robot as added, and as the API and the streams show it."""

from __future__ import annotations

from typing import Any

from pydantic import ConfigDict, Field

from service.schemas.common import Mode, Out, Pose, PoseIn, RobotId, Strict, Velocity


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
