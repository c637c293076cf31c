"""/robots: a robot as added, and as the API and the streams show it."""

from __future__ import annotations

from typing import Literal

from pydantic import ConfigDict, Field, model_validator

from service.jsontypes import JSONObject
from service.schemas.common import Mode, Out, Pose, PoseIn, RobotId, Strict, Velocity

# a VDA 5050 topic level: no MQTT wildcard or separator, no NUL
TopicLevel = Field(min_length=1, max_length=64, pattern=r"^[^/#+\x00]+$")
Source = Literal["sim", "vda5050"]


class VehicleIn(Strict):
    manufacturer: str = TopicLevel
    serial_number: str = TopicLevel


class RobotCreate(Strict):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"id": "amr-1", "pose": {"x": 0, "y": 0, "theta": 0}},
                {
                    "id": "agv-7",
                    "pose": {"x": 5, "y": 5, "theta": 0},
                    "source": "vda5050",
                    "vehicle": {"manufacturer": "acme", "serial_number": "agv-7"},
                },
            ]
        }
    )

    id: RobotId
    pose: PoseIn = Field(description="where it stands; a VDA 5050 vehicle's own reports replace it")
    source: Source = Field(
        "sim", description="sim: ontime simulates it; vda5050: a vehicle over MQTT"
    )
    vehicle: VehicleIn | None = Field(
        None, description="the VDA 5050 vehicle (with source vda5050 only)"
    )

    @model_validator(mode="after")
    def _vehicle_with_source(self) -> RobotCreate:
        if self.source == "vda5050" and self.vehicle is None:
            raise ValueError(
                "source vda5050 needs vehicle: {manufacturer, serial_number} as in its topics"
            )
        if self.source == "sim" and self.vehicle is not None:
            raise ValueError('vehicle goes with source "vda5050" only: drop it, or set source')
        return self


class VehiclePublic(Out):
    """A VDA 5050 vehicle as ontime follows it."""

    manufacturer: str
    serial_number: str
    connection: Literal["ONLINE", "OFFLINE", "CONNECTIONBROKEN"] | None = Field(
        description="its last connection message (null: none yet)"
    )
    stale: bool = Field(description="silent longer than its own stated interval")
    limits_source: Literal["factsheet", "default"] = Field(
        description="where its motion limits come from: its factsheet, or ontime's max limits"
    )
    speed_max_mps: float = Field(description="[m/s]")
    acceleration_max_mps2: float = Field(description="[m/s²]")
    deceleration_max_mps2: float = Field(description="[m/s²]")
    order_id: str | None = Field(description="the order of its running mission")
    order_update_id: int | None = None
    order_header_id: int | None = Field(None, description="the headerId of that order")


ROBOT_EXAMPLE: JSONObject = {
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
    worker: int = Field(description="index of the worker process that runs it (-1: none)")
    source: Source = "sim"
    vehicle: VehiclePublic | None = None
