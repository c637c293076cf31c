"""The live state of a robot and of a queued or running mission: typed, never a row."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from service.fleet.causes import Attribution
from service.fleet.status import MissionStatus
from service.store.records import EventRecord, LegRecord, MissionRecord

if TYPE_CHECKING:
    from service.messages import ProfileMsg
    from service.schemas.forecast import DispatchPublic
    from service.workers.protocol import Checkpoint, TelemetrySample
    from sim.planning import MissionPlan
    from sim.types import MissionSpec, Pose


@dataclass(slots=True)
class RobotState:
    id: str
    worker: int
    pose: Pose
    created_at: str
    tel: TelemetrySample | None = None  # the latest sample
    mission_id: str | None = None  # the mission that holds it: starting or running
    queue: deque[str] = field(default_factory=deque)  # queued mission ids, in order
    high_k: int = -1  # highest step whose records were handled
    replay_until: int = -1  # after a restart, records up to this step are repeats
    ckpt: Checkpoint | None = None
    profile: ProfileMsg | None = None  # the latest profile message, for snapshots
    free_world: float = -math.inf  # [s] world time its last mission ended
    freed_by: str | None = None  # that mission


@dataclass(slots=True)
class MissionState:
    """A queued or running mission: its record as stored, its legs, and its plan."""

    record: MissionRecord
    legs: list[LegRecord]
    spec: MissionSpec  # start: where it was planned from
    plan: MissionPlan  # the plan the robot runs (on its schedule once started)
    deadline_world: float  # [s] world time by which it must end, fixed at submit
    submitted_start_world: float  # [s] its predicted start when it was submitted
    start_at_world: float | None = None  # [s] world time before which it does not start
    started_world: float | None = None  # [s] world time at its t_s = 0
    starting: bool = False  # the start command is out, no answer yet
    causes: Attribution = field(default_factory=Attribution)
    obstacle_events: list[EventRecord] = field(default_factory=list)  # for the obstacle model
    dispatch: DispatchPublic | None = None  # how its robot was chosen, if ontime chose it
    seed_key: str = ""  # seeds its forecast's draws (service.fleet.forecasts.seed_of)

    @property
    def id(self) -> str:
        return self.record.id

    @property
    def robot_id(self) -> str:
        return self.record.robot_id

    @property
    def status(self) -> MissionStatus:
        return self.record.status

    @property
    def running(self) -> bool:
        """Started on its robot, and the robot said so."""
        return self.record.status is MissionStatus.RUNNING
