"""The stream messages of /ws/telemetry and /ws/alerts, each defined once, and their JSON.

The fleet builds them, the hub fans them out (the latest per `key` wins for a slow
reader), the WebSocket routes and the dashboard read them; docs/streams.md describes the
same shapes for clients. They are msgspec structs: a pose per robot at 10 Hz is built
and encoded in a few microseconds. A mission, robot or obstacle inside one is the REST
model of it (service.schemas), so that the stream and the API show the same shape.
NaN and inf are encoded as null.
"""

from __future__ import annotations

from typing import Literal

import msgspec
from pydantic import BaseModel

from service.schemas import (
    AlertType,
    MissionPublic,
    Mode,
    ObstaclePublic,
    RobotPublic,
)

Topic = Literal["telemetry", "alerts"]
Key = tuple[str, str]


class _Message(msgspec.Struct, tag_field="type", kw_only=True):
    def key(self) -> Key | None:
        """The slot this message overwrites in a slow reader's queue; None: a one-off."""
        return None

    def robot(self) -> str | None:
        """The robot this message is about; None: every robot's stream carries it."""
        return None


class Velocity(msgspec.Struct):
    """VDA 5050 naming, world frame."""

    vx: float  # [m/s]
    vy: float  # [m/s]
    omega: float  # [rad/s]


class PoseMsg(_Message, tag="pose", kw_only=True):
    """A robot's estimated state, 10 Hz of wall time per robot and at once on a change of
    mode or a margin crossing."""

    robot_id: str
    mission_id: str | None
    t_s: float | None  # [s] since its mission started
    time: str
    x: float
    y: float
    theta: float
    velocity: Velocity
    speed_mps: float | None
    v_ref_mps: float | None
    mode: Mode
    leg: int | None
    margin_s: float | None
    lateness_s: float | None

    def key(self) -> Key:
        return ("pose", self.robot_id)

    def robot(self) -> str:
        return self.robot_id


class ProfileMsg(_Message, tag="profile", kw_only=True):
    """The reference speed profile: `planned` at the start, `reconfigured` after a re-plan."""

    robot_id: str
    mission_id: str | None
    reason: str | None
    t_s: list[float]
    v_mps: list[float]

    def key(self) -> Key:
        return ("profile", self.robot_id)

    def robot(self) -> str:
        return self.robot_id


class MissionMsg(_Message, tag="mission", kw_only=True):
    """A mission was created or changed status."""

    mission: MissionPublic

    def key(self) -> Key:
        return ("mission", self.mission.id)

    def robot(self) -> str:
        return self.mission.robot_id


class ObstacleMsg(_Message, tag="obstacle", kw_only=True):
    event: Literal["added", "removed"]
    obstacle: ObstaclePublic

    def key(self) -> Key:
        return ("obstacle", self.obstacle.id)


class EventMsg(_Message, tag="event", kw_only=True):
    """A navigator event, a margin crossing, or a worker fault."""

    robot_id: str
    mission_id: str | None
    t_s: float | None
    time: str
    kind: str
    data: dict[str, object]

    def robot(self) -> str:
        return self.robot_id


class AlertMsg(msgspec.Struct, kw_only=True):
    """An alert of /ws/alerts; its `type` is the kind of alert. The last five fields are
    robot_stuck's (null in the other alerts)."""

    type: AlertType
    robot_id: str
    mission_id: str | None
    t_s: float | None
    time: str
    margin_s: float | None
    predicted_lateness_s: float | None
    message: str
    waiting_for: str | None = None  # the robot it yields to or stopped for, if one is known
    mode: Mode | None = None  # the robot's mode while it stands
    still_s: float | None = None  # [s] world time it has stood still
    x: float | None = None  # [m] true position where it stands, world frame
    y: float | None = None  # [m]

    def key(self) -> Key | None:
        return None

    def robot(self) -> str:
        return self.robot_id


class YieldOut(msgspec.Struct, kw_only=True):
    """A right-of-way decision in force: `robot_id` waits at `hold` until `for_robot` has
    left the stretch `zone` (its two ends on the waiting robot's route)."""

    robot_id: str
    for_robot: str
    kind: str  # head_on | crossing
    reason: str
    hold: tuple[float, float]  # [m]
    zone: tuple[tuple[float, float], tuple[float, float]]  # [m]
    release_at: str | None  # ISO 8601: when the other is predicted to have left it


class ReservationOut(msgspec.Struct, kw_only=True):
    """The stretch of its route a robot holds, ahead of where it stands: the corners it will
    pass, then the farthest point it may reach."""

    robot_id: str
    path: list[tuple[float, float]]  # [m]


class TrafficMsg(_Message, tag="traffic", kw_only=True):
    """Who waits for whom and who holds which stretch now, sent whenever that changes (and
    in every snapshot)."""

    yields: list[YieldOut]
    reservations: list[ReservationOut] = []

    def key(self) -> Key:
        return ("traffic", "")


class SnapshotMsg(_Message, tag="snapshot", kw_only=True):
    """The first message of /ws/telemetry: what is live now (queued and running missions)."""

    robots: list[RobotPublic]
    missions: list[MissionPublic]  # every running one, and the first queued ones
    queued_total: int  # how many missions are queued (the snapshot lists at most 100)
    obstacles: list[ObstaclePublic]
    map: dict[str, object]
    yields: list[YieldOut] = []  # the traffic decisions in force (as `traffic` sends them)
    reservations: list[ReservationOut] = []  # the stretches held (as `traffic` sends them)


TelemetryMessage = (
    PoseMsg | ProfileMsg | MissionMsg | ObstacleMsg | EventMsg | TrafficMsg | SnapshotMsg
)
StreamMessage = TelemetryMessage | AlertMsg


def _model(obj: object) -> object:
    if isinstance(obj, BaseModel):
        return obj.model_dump(mode="python")
    raise TypeError(f"A stream message cannot carry a {type(obj).__name__}.")


_encoder = msgspec.json.Encoder(enc_hook=_model)


def encode(msg: StreamMessage) -> str:
    """The message as JSON text: the one encoding of every stream (NaN and inf: null)."""
    return _encoder.encode(msg).decode()
