"""The worker pipe's contract: every command to a worker and every record from it, typed once.

Both sides import these and nothing else crosses the pipe. They are msgspec structs:
pickled, a batch of them costs about what the positional tuples did, a third to a tenth of
a slotted dataclass (`ontime bench --only pipe`, figures in BENCHMARKS.md).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import msgspec

if TYPE_CHECKING:
    from sim.events import SpeedProfile
    from sim.planning import LegProblem, MissionPlan
    from sim.shared import RobotState
    from sim.traffic import Yield
    from sim.types import MissionSpec, Mode, Obstacle, Pose
else:  # msgspec reads the annotations at class creation; the sim types stay opaque here
    LegProblem = MissionPlan = MissionSpec = Obstacle = Pose = RobotState = Yield = object
    SpeedProfile = object
    Mode = str

PUBLISH = 1  # a telemetry flag: due on the wire
HISTORY = 2  # a telemetry flag: due in the history (sim rate)


class _Msg(msgspec.Struct, frozen=True, array_like=True):
    pass


# --- commands: API process -> worker -------------------------------------------------


class AddRobot(_Msg, frozen=True, array_like=True):
    robot_id: str
    pose: Pose


class RestoreRobot(_Msg, frozen=True, array_like=True):
    """Resume a robot from its last checkpoint (after its worker died)."""

    robot_id: str
    checkpoint: Checkpoint
    mission_id: str | None  # the mission it runs, if its checkpoint is of a running one


class ResetRobot(_Msg, frozen=True, array_like=True):
    """Put an idle robot back at `pose`, keeping its step counter."""

    robot_id: str
    pose: Pose


class RemoveRobot(_Msg, frozen=True, array_like=True):
    robot_id: str


class StartMission(_Msg, frozen=True, array_like=True):
    """Start `spec` now. `plan` is the API's plan of it, reused when the robot stands where
    the plan starts; from anywhere else the worker plans again from the robot's pose.
    Either way the plan runs on the mission's schedule (`sim.planning.on_schedule`): it
    must end by world time `deadline_world_s`. It starts at world time `at_world_s` (when
    the robot became free for it) if the robot has stood idle since: the command takes a
    while to arrive, and the robot steps from then to catch up, as a late worker does.
    `alone`: the robot was the only one of the fleet (no other robot, no vehicle) when the
    API sent it: it needs no grant to set off. Otherwise it waits where it stands until a
    traffic decision has seen its route: a worker cannot tell by itself (the others'
    states reach it late, and not at all from far away)."""

    robot_id: str
    mission_id: str
    spec: MissionSpec
    plan: MissionPlan
    deadline_world_s: float  # [s] world time
    at_world_s: float  # [s] world time
    alone: bool = False


class CancelMission(_Msg, frozen=True, array_like=True):
    robot_id: str
    mission_id: str | None  # None: whatever it runs


class ObstaclesChanged(_Msg, frozen=True, array_like=True):
    """A change of the shared world's obstacles: added (or re-sent), and removed by an
    operator (their ids are never resurrected, e.g. by steps repeated after a restart)."""

    added: tuple[Obstacle, ...] = ()
    removed: tuple[str, ...] = ()


class TrafficOrder(_Msg, frozen=True, array_like=True):
    """The traffic rules' word for one robot: where to wait for whom (None: nowhere), and
    the robots it may treat as standing obstacles; `seen_s`: the world time of the state
    of the robot that the decision saw (-inf: it saw none). A robot whose mission began
    after that state waits where it stands: the rules have not seen its route yet."""

    robot_id: str
    order: Yield | None
    standing: tuple[str, ...] = ()
    seen_s: float = -math.inf


class WorldShared(_Msg, frozen=True, array_like=True):
    """The shared world as the API process last heard of it: the true states of the other
    workers' robots near this worker's own (the worker shows their footprints to its
    robots' lasers), the traffic orders of this worker's robots, and how many robots the
    other workers have in all (near or not)."""

    states: tuple[RobotState, ...]
    orders: tuple[TrafficOrder, ...] = ()
    elsewhere: int = 0


class Stop(_Msg, frozen=True, array_like=True):
    pass


Command = (
    AddRobot
    | RestoreRobot
    | ResetRobot
    | RemoveRobot
    | StartMission
    | CancelMission
    | ObstaclesChanged
    | WorldShared
    | Stop
)


# --- records: worker -> API process ---------------------------------------------------


class TelemetrySample(_Msg, frozen=True, array_like=True):
    """What a robot reports (its estimated state): `sim.robot.Telemetry`, field for field."""

    mission_id: str | None
    t_s: float | None  # [s] since mission start
    x: float  # [m]
    y: float  # [m]
    theta: float  # [rad]
    vx: float  # [m/s] world frame
    vy: float  # [m/s]
    omega: float  # [rad/s]
    speed_mps: float
    v_ref_mps: float
    mode: Mode
    leg: int | None  # 1-based
    margin_s: float | None
    lateness_s: float | None  # predicted while running, final once done


class Checkpoint(_Msg, frozen=True, array_like=True):
    k: int  # the robot's step count at the checkpoint
    world_t_s: float  # [s] world time at the end of step k
    blob: bytes


class TelemetryRec(_Msg, frozen=True, array_like=True):
    """A telemetry sample after step `k`; `flags` says where it is due (PUBLISH, HISTORY)."""

    robot_id: str
    k: int
    telemetry: TelemetrySample
    flags: int
    # [s] Unix wall time the worker made the record (0: not known); for /metrics only, the
    # simulation never reads it
    made_s: float = 0.0


class EventRec(_Msg, frozen=True, array_like=True):
    """A navigator event of step `k`."""

    robot_id: str
    k: int
    mission_id: str | None
    t_s: float  # [s] since mission start
    kind: str
    data: dict[str, object]
    made_s: float = 0.0  # [s] Unix wall time the worker made the record (0: not known)


class ProfileRec(_Msg, frozen=True, array_like=True):
    """The reference speed profile the navigator set at step `k`, the sim's value as it is:
    for the telemetry stream and the snapshots, never the history."""

    robot_id: str
    k: int
    mission_id: str | None
    profile: SpeedProfile


class SpawnRec(_Msg, frozen=True, array_like=True):
    """One of a mission's own disturbances appeared at step `k`."""

    robot_id: str
    k: int
    obstacle: Obstacle


class CheckpointRec(_Msg, frozen=True, array_like=True):
    robot_id: str
    checkpoint: Checkpoint


class StartedRec(_Msg, frozen=True, array_like=True):
    """The mission runs from world time `world_t_s`; `plan` is set when the worker planned
    again (the robot was not where the API's plan starts), None when it used that plan;
    either on the mission's schedule (`on_schedule` to its deadline from `world_t_s`)."""

    robot_id: str
    mission_id: str
    world_t_s: float
    k: int
    start: Pose
    plan: MissionPlan | None


class StartFailedRec(_Msg, frozen=True, array_like=True):
    robot_id: str
    mission_id: str
    message: str
    problems: tuple[LegProblem, ...] = ()


class RobotStateRec(_Msg, frozen=True, array_like=True):
    """A robot's true state for the shared world, at the laser rate while it drives."""

    robot_id: str
    k: int
    state: RobotState


class StatsRec(_Msg, frozen=True, array_like=True):
    steps: int  # control periods stepped since the worker started
    late_steps: int  # of those, stepped more than one period late
    # [s] wall the worker spent writing its records to the API (blocked on a full pipe)
    send_blocked_s: float = 0.0


Record = (
    TelemetryRec
    | EventRec
    | ProfileRec
    | SpawnRec
    | CheckpointRec
    | StartedRec
    | StartFailedRec
    | RobotStateRec
    | StatsRec
)
