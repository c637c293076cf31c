"""The two seams of the worker layer: what a worker simulates, and what the fleet drives.

`SimBackend` makes robots and loads maps inside a worker (the real simulation, or a
stand-in in the pool's own tests). `WorkerBackend` is everything the fleet may ask of the
robots' hosts; the process pool and the in-process backend both implement it, so the
fleet never sees processes, pipes or slots. `FleetSink` is what a backend calls back, on
the event loop.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from service.workers.protocol import (
    Checkpoint,
    ObstaclesChanged,
    Record,
    TrafficOrder,
    WorldShared,
)

if TYPE_CHECKING:
    from sim.fabmap import FabMap
    from sim.planning import MissionPlan
    from sim.robot import StepOutput, Telemetry
    from sim.shared import RobotState
    from sim.traffic import Yield
    from sim.types import MissionSpec, Obstacle, Pose


class StepConfig(Protocol):
    @property
    def dt_s(self) -> float:
        """[s] control period"""
        ...


class SimRobot(Protocol):
    """One simulated robot as a worker steps it (`sim.robot.RobotSim`)."""

    @property
    def mission_active(self) -> bool: ...

    @property
    def moving(self) -> bool:
        """Whether it must be stepped: a mission, or a move without one (to a refuge)."""
        ...

    def pose(self) -> Pose: ...
    def mission_time(self) -> float | None: ...
    def telemetry(self) -> Telemetry: ...
    def start_mission(
        self,
        spec: MissionSpec,
        mission_id: str,
        plan: MissionPlan | None = None,
        deadline_s: float | None = None,
    ) -> MissionPlan: ...
    def cancel(self) -> None: ...
    def step(self, obstacles: Sequence[Obstacle], world_t_s: float) -> StepOutput: ...
    def checkpoint(self) -> bytes: ...
    def shared_state(
        self, robot_id: str, world_t_s: float, eta: tuple[tuple[float, float], ...] | None = None
    ) -> RobotState:
        """Its true state for the shared world (`sim.shared.RobotState`)."""
        ...

    def set_traffic(self, order: Yield | None, standing: frozenset[str] = ...) -> None:
        """The traffic rules' word for it (`sim.traffic`)."""
        ...

    @property
    def config(self) -> StepConfig: ...


class SimBackend(Protocol):
    """Makes robots and maps in a worker. Must pickle: it is sent to each worker process."""

    def new_robot(self, pose: Pose, fab_map: FabMap) -> SimRobot: ...
    def restore_robot(self, blob: bytes, fab_map: FabMap) -> SimRobot: ...
    def load_map(self, name: str) -> FabMap: ...


@dataclass(frozen=True, slots=True)
class WorkerStatus:
    """One worker as /healthz shows it."""

    index: int
    pid: int | None
    alive: bool
    restarts: int
    robots: tuple[str, ...]
    steps: int  # control periods stepped since it started
    late_steps: int  # of those, stepped more than one period late
    send_blocked_s: float = 0.0  # [s] wall spent writing records to the API process
    ready: bool = True  # alive and heard from since it (re)started: it runs its robots
    # what the slot's earlier processes stepped before they died: with `steps`, a count
    # that only grows over the service's life (/metrics)
    earlier_steps: int = 0
    earlier_late_steps: int = 0


@dataclass(frozen=True, slots=True)
class WorkerRestart:
    """A worker died and a new one took its slot; it holds none of its robots yet."""

    index: int
    old_pid: int | None
    new_pid: int | None
    exitcode: int | None
    robots: tuple[str, ...]  # the robots it ran, to be restored on the new one


class FleetSink(Protocol):
    """What a backend calls, always on the event loop."""

    def on_records(self, worker: int, records: Sequence[Record]) -> None: ...
    def on_worker_restarted(self, restart: WorkerRestart) -> None: ...


class WorkerBackend(Protocol):
    """The robots' hosts, as the fleet drives them. Every call returns at once."""

    def start(self, sink: FleetSink) -> None: ...
    def begin_stop(self) -> None:
        """The service is stopping: a worker that dies now is not restarted (signal-safe)."""
        ...

    def stop(self) -> None: ...
    def add_robot(self, robot_id: str, pose: Pose) -> int:
        """Place a new robot on the least loaded worker; return that worker's index."""
        ...

    def restore_robot(
        self, robot_id: str, checkpoint: Checkpoint, mission_id: str | None
    ) -> None: ...
    def reset_robot(self, robot_id: str, pose: Pose) -> None: ...
    def remove_robot(self, robot_id: str) -> None: ...
    def start_mission(
        self,
        robot_id: str,
        mission_id: str,
        spec: MissionSpec,
        plan: MissionPlan,
        deadline_world_s: float,
        at_world_s: float,
    ) -> None: ...
    def cancel_mission(self, robot_id: str, mission_id: str | None) -> None: ...
    def change_obstacles(self, change: ObstaclesChanged) -> None:
        """Tell every worker."""
        ...

    def share_world(
        self, states: tuple[RobotState, ...], orders: Mapping[str, TrafficOrder]
    ) -> None:
        """Tell every worker the other workers' robots' states, and its own robots' traffic
        orders."""
        ...

    def status(self) -> list[WorkerStatus]: ...


def world_for(
    placement: Placement,
    index: int,
    states: tuple[RobotState, ...],
    orders: Mapping[str, TrafficOrder],
) -> WorldShared:
    """What worker `index` is told of the shared world: the others' robots, its own orders."""
    mine = tuple(o for rid, o in orders.items() if placement.worker_of(rid) == index)
    others = tuple(s for s in states if placement.worker_of(s.id) != index)
    return WorldShared(others, mine)


class Placement:
    """Which worker runs which robot; a new robot goes to the least loaded (lowest index
    on a tie). Both backends place robots with it."""

    def __init__(self, n: int) -> None:
        self._robots: list[set[str]] = [set() for _ in range(n)]
        self._where: dict[str, int] = {}

    def place(self, robot_id: str) -> int:
        index = min(range(len(self._robots)), key=lambda i: (len(self._robots[i]), i))
        self._robots[index].add(robot_id)
        self._where[robot_id] = index
        return index

    def remove(self, robot_id: str) -> int | None:
        index = self._where.pop(robot_id, None)
        if index is not None:
            self._robots[index].discard(robot_id)
        return index

    def worker_of(self, robot_id: str) -> int | None:
        return self._where.get(robot_id)

    def robots_on(self, index: int) -> tuple[str, ...]:
        return tuple(sorted(self._robots[index]))
