"""What a robot's navigator did, one frozen type per kind of event, and `wire`, the one place
that turns an event into the kind and data the workers, the API and the history carry.

Each event keeps its values as the navigator had them; `wire` rounds them as the wire has
them (places to the millimetre, speeds and stops to 0.1 mm/s and 0.1 mm, times to the
millisecond) and spells the keys of each kind. `t_s` is the mission time [s] of every kind.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, assert_never

from sim.causes import Cause, text_of
from sim.types import Action

ReplanReason = Literal["late_start", "obstacle_left", "bypassed", "yielded"]
ProfileReason = Literal["planned", "reconfigured"]
BypassStage = Literal["aside", "forward", "back"]


@dataclass(frozen=True, slots=True)
class ObstacleDetected:
    """An obstacle ahead on the leg: what it is, and the stop short of it."""

    kind: ClassVar[str] = "obstacle_detected"
    t_s: float
    leg: int  # 1-based
    distance_m: float  # [m] from the robot to its near face, along the leg
    speed_mps: float  # [m/s] the robot's, along the leg
    stop_in_m: float  # [m] from the robot to where it stops
    cause: Cause | None  # what it is (the world knows), None: unknown
    x: float  # [m] where the robot was, world frame: the obstacle model's place of it
    y: float  # [m]


@dataclass(frozen=True, slots=True)
class ObstacleAction:
    """Stopped before an obstacle: what the robot does about it."""

    kind: ClassVar[str] = "obstacle_action"
    t_s: float
    leg: int
    action: Action


@dataclass(frozen=True, slots=True)
class ObstacleCleared:
    """The robot is past the obstacle, or it left: what the robot did, what it cost."""

    kind: ClassVar[str] = "obstacle_cleared"
    t_s: float
    action: Action
    delay_s: float  # [s] behind the profile in force when it was seen (to the ms)
    seen: tuple[str, ...] = ()
    """The fab's obstacles ("obstacle:<id>", robots aside) the lasers saw in the way while
    the robot dealt with it, it included, sorted: the obstacle model counts each."""


@dataclass(frozen=True, slots=True)
class Replanned:
    """The leg goes on with a new profile (a recovery at the max limits)."""

    kind: ClassVar[str] = "replanned"
    t_s: float
    leg: int
    reason: ReplanReason


@dataclass(frozen=True, slots=True)
class SpeedProfile:
    """The reference speed from now to the end if nothing else happens."""

    kind: ClassVar[str] = "profile"
    t_s: float
    reason: ProfileReason
    times_s: tuple[float, ...]  # [s] mission time of each breakpoint (to 0.1 ms)
    speeds_mps: tuple[float, ...]  # [m/s] the speed there; linear in between


@dataclass(frozen=True, slots=True)
class LegCompleted:
    """The robot is at rest at the leg's waypoint."""

    kind: ClassVar[str] = "leg_completed"
    t_s: float
    index: int  # 1-based
    planned_end_s: float  # [s] mission time
    actual_end_s: float  # [s]
    lateness_s: float  # [s] 0 when on time


@dataclass(frozen=True, slots=True)
class MissionCompleted:
    """The robot is at rest at the last waypoint."""

    kind: ClassVar[str] = "mission_completed"
    t_s: float
    final_lateness_s: float  # [s]
    legs: tuple[Mapping[str, Any], ...]  # the legs' results (`MissionRun.record_leg`)
    obstacles: tuple[Mapping[str, Any], ...]  # `MissionRun.obstacle_summary`


@dataclass(frozen=True, slots=True)
class YieldStarted:
    """The traffic order holds the robot short of a stretch another robot goes through
    first: it stops at the hold point (or waits where it is)."""

    kind: ClassVar[str] = "yield_started"
    t_s: float
    leg: int
    for_robot: str  # "": none yet (its grant is not confirmed)
    order_kind: str  # the order's kind (`sim.traffic.Yield.kind`)
    reason: str  # why it waits, in words
    hold_in_m: float  # [m] from the robot to where it stops
    release_t_s: float  # [s] mission time it is predicted to go on


@dataclass(frozen=True, slots=True)
class YieldEnded:
    """The wait for a robot is over (released, or now a wait for another one)."""

    kind: ClassVar[str] = "yield_ended"
    t_s: float
    for_robot: str | None
    delay_s: float  # [s] behind the profile it was measured against (to the ms)


@dataclass(frozen=True, slots=True)
class RefugeTaken:
    """The robot leaves its leg for a refuge beside it (a swap of ends)."""

    kind: ClassVar[str] = "refuge_taken"
    t_s: float
    leg: int
    x: float  # [m] the refuge, world frame
    y: float  # [m]


@dataclass(frozen=True, slots=True)
class RefugeLeft:
    """The robot goes back from its refuge onto its leg."""

    kind: ClassVar[str] = "refuge_left"
    t_s: float
    leg: int


@dataclass(frozen=True, slots=True)
class BypassHeld:
    """Something stands in the bypass's way: the robot stops short of it."""

    kind: ClassVar[str] = "bypass_held"
    t_s: float
    stage: BypassStage
    distance_m: float  # [m] from the robot to it along its line (0 beside a waypoint)


@dataclass(frozen=True, slots=True)
class BypassResumed:
    """The bypass's way has been seen clear: the robot goes on."""

    kind: ClassVar[str] = "bypass_resumed"
    t_s: float
    stage: BypassStage


NavEvent = (
    ObstacleDetected
    | ObstacleAction
    | ObstacleCleared
    | Replanned
    | SpeedProfile
    | LegCompleted
    | MissionCompleted
    | YieldStarted
    | YieldEnded
    | RefugeTaken
    | RefugeLeft
    | BypassHeld
    | BypassResumed
)
"""Something a robot's navigator did that a person or the history wants to know."""


def wire(ev: NavEvent) -> tuple[str, dict[str, Any]]:
    """The kind and data of `ev` as the workers send them and the API and the history
    carry them (the data's keys in this order)."""
    match ev:
        case ObstacleDetected():
            data: dict[str, Any] = {
                "leg": ev.leg,
                "distance_m": round(ev.distance_m, 3),
                "speed_mps": round(ev.speed_mps, 4),
                "stop_in_m": round(ev.stop_in_m, 4),
                "cause": text_of(ev.cause),
                "x": round(ev.x, 3),
                "y": round(ev.y, 3),
            }
        case ObstacleAction():
            data = {"leg": ev.leg, "action": ev.action}
        case ObstacleCleared():
            data = {"action": ev.action, "delay_s": ev.delay_s, "seen": list(ev.seen)}
        case Replanned():
            data = {"leg": ev.leg, "reason": ev.reason}
        case SpeedProfile():
            data = {"reason": ev.reason, "t_s": list(ev.times_s), "v_mps": list(ev.speeds_mps)}
        case LegCompleted():
            data = {
                "index": ev.index,
                "planned_end_s": ev.planned_end_s,
                "actual_end_s": ev.actual_end_s,
                "lateness_s": ev.lateness_s,
            }
        case MissionCompleted():
            data = {
                "final_lateness_s": ev.final_lateness_s,
                "legs": [dict(r) for r in ev.legs],
                "obstacles": [dict(o) for o in ev.obstacles],
            }
        case YieldStarted():
            data = {
                "leg": ev.leg,
                "for_robot": ev.for_robot,
                "kind": ev.order_kind,
                "reason": ev.reason,
                "hold_in_m": round(ev.hold_in_m, 3),
                "release_t_s": round(ev.release_t_s, 3),
            }
        case YieldEnded():
            data = {"for_robot": ev.for_robot, "delay_s": ev.delay_s}
        case RefugeTaken():
            data = {"leg": ev.leg, "x": round(ev.x, 3), "y": round(ev.y, 3)}
        case RefugeLeft():
            data = {"leg": ev.leg}
        case BypassHeld():
            data = {"stage": ev.stage, "distance_m": round(ev.distance_m, 3)}
        case BypassResumed():
            data = {"stage": ev.stage}
        case _:
            assert_never(ev)
    return ev.kind, data
