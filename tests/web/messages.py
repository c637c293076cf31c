"""Stream messages for the dashboard's tests, built as the hub holds them (service.messages),
with what a test does not name left at a plain value."""

from __future__ import annotations

from typing import Any

from cli.benchmarks.dashboard import mission_public
from service.messages import (
    AlertMsg,
    MissionMsg,
    PoseMsg,
    ProfileMsg,
    ReservationOut,
    SnapshotMsg,
    TrafficMsg,
    Velocity,
    YieldOut,
)
from service.schemas import AlertType, MissionPublic, ObstaclePublic, RobotPublic

TIME = "2025-01-01T00:00:00+00:00"


def pose(
    robot: str = "r1", mission: str | None = "m1", t: float | None = 1.0, **kw: Any
) -> PoseMsg:
    fields: dict[str, Any] = {
        "robot_id": robot, "mission_id": mission, "t_s": t, "time": TIME, "x": 1.0, "y": 2.0,
        "theta": 0.5, "velocity": Velocity(0.5, 0.0, 0.0), "speed_mps": 0.5, "v_ref_mps": 0.5,
        "mode": "following", "leg": 1, "margin_s": 4.0, "lateness_s": 0.0,
    }  # fmt: skip
    return PoseMsg(**(fields | kw))


def profile(
    reason: str, t: list[float], v: list[float], robot: str = "r1", mission: str | None = "m1"
) -> ProfileMsg:
    return ProfileMsg(robot_id=robot, mission_id=mission, reason=reason, t_s=t, v_mps=v)


MISSION: dict[str, Any] = {
    "id": "m1", "robot_id": "r1", "status": "running", "policy": "asap",
    "start": {"x": 0.0, "y": 0.0, "theta": 0.0},
    "waypoints": [{"x": 5.0, "y": 0.0, "theta": 0.0, "duration_s": 10.0},
                  {"x": 5.0, "y": 4.0, "theta": 1.57, "duration_s": 8.0}],
    "deadline_s": 18.0, "margin_s": 3.0, "lateness_s": 0.0,
}  # fmt: skip


def mission(**kw: Any) -> MissionPublic:
    """MISSION with the fields of `kw` instead."""
    return mission_public(**(MISSION | kw))


def mission_msg(**kw: Any) -> MissionMsg:
    return MissionMsg(mission=mission(**kw))


def obstacle(obstacle_id: str = "o1", **kw: Any) -> ObstaclePublic:
    fields: dict[str, Any] = {
        "id": obstacle_id, "x": 3.0, "y": 1.0, "yaw": 0.0, "width_m": 0.8, "depth_m": 0.5,
        "lifetime_s": None, "appeared_at": TIME,
    }  # fmt: skip
    return ObstaclePublic(**(fields | kw))


def alert(kind: AlertType, robot: str = "r1", **kw: Any) -> AlertMsg:
    fields: dict[str, Any] = {
        "type": kind, "robot_id": robot, "mission_id": "m1", "t_s": 3.0, "time": TIME,
        "margin_s": -1.0, "predicted_lateness_s": 1.0, "message": f"{robot} late",
    }  # fmt: skip
    return AlertMsg(**(fields | kw))


def yield_out(robot: str = "a", for_robot: str = "b") -> YieldOut:
    return YieldOut(
        robot_id=robot, for_robot=for_robot, kind="head_on", reason="smaller margin",
        hold=(50.0, 52.2), zone=((50.0, 51.2), (90.0, 0.0)), release_at=None,
    )  # fmt: skip


def traffic(
    yields: list[YieldOut] | None = None,
    reservations: list[tuple[str, list[tuple[float, float]]]] | None = None,
) -> TrafficMsg:
    held = [ReservationOut(robot_id=r, path=p) for r, p in reservations or ()]
    return TrafficMsg(yields=yields or [], reservations=held)


def snapshot(
    robots: list[RobotPublic] | None = None,
    missions: list[MissionPublic] | None = None,
    obstacles: list[ObstaclePublic] | None = None,
    fab_map: dict[str, Any] | None = None,
) -> SnapshotMsg:
    return SnapshotMsg(
        robots=robots or [], missions=missions or [], queued_total=0,
        obstacles=obstacles or [], map=fab_map or {},
    )  # fmt: skip


def bare_pose(robot: str, mission: str | None, t: float | None, **kw: Any) -> PoseMsg:
    """A pose at the origin with only what `kw` names known (the rest null, the mode idle)."""
    fields: dict[str, Any] = {
        "x": 0.0, "y": 0.0, "theta": 0.0, "velocity": Velocity(0.0, 0.0, 0.0),
        "speed_mps": None, "v_ref_mps": None, "mode": "idle", "leg": None, "margin_s": None,
        "lateness_s": None,
    }  # fmt: skip
    return pose(robot, mission, t, **(fields | kw))
