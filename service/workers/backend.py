"""The two seams of the worker layer: what a worker simulates, and what the fleet drives.

`SimBackend` makes robots and loads maps inside a worker (the real simulation, or a
stand-in in the pool's own tests). `WorkerBackend` is everything the fleet may ask of the
robots' hosts; the process pool and the in-process backend both implement it, so the
fleet never sees processes, pipes or slots. `FleetSink` is what a backend calls back, on
the event loop.
"""

from __future__ import annotations

import math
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
from sim.params import SimConfig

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
        others: int = 0,
    ) -> None:
        """Start a mission on the robot's worker; `others`: how many agents that this
        backend does not run share the world (vehicles): with none and no other robot, the
        robot sets off without waiting for a traffic decision."""
        ...

    def cancel_mission(self, robot_id: str, mission_id: str | None) -> None: ...
    def change_obstacles(self, change: ObstaclesChanged) -> None:
        """Tell every worker."""
        ...

    def share_world(
        self, states: tuple[RobotState, ...], orders: Mapping[str, TrafficOrder]
    ) -> None:
        """Tell every worker the other workers' robots' states (those near its own,
        `worlds_for`), and its own robots' traffic orders."""
        ...

    def status(self) -> list[WorkerStatus]: ...


# [m] another worker's robot is relayed to a worker when it stands this near one of the
# worker's own: the workers' view radius (the lasers' range and 2 m, `Worker.world`) and a
# margin for the motion of both between two relays (0.1 s of world time at 2 m/s each is
# 0.4 m; the rest for a relay that comes late)
RELAY_REACH_M = SimConfig().sensors.laser_range_m + 2.0 + 2.0


def _cell(x: float, y: float, size_m: float) -> tuple[int, int] | None:
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    return math.floor(x / size_m), math.floor(y / size_m)


def worlds_for(
    placement: Placement,
    n: int,
    states: tuple[RobotState, ...],
    orders: Mapping[str, TrafficOrder],
    reach_m: float = RELAY_REACH_M,
) -> list[WorldShared]:
    """What each of the `n` workers is told of the shared world: the other workers' robots
    within `reach_m` [m] of one of its own, how many they are in all, and its own orders.

    Near is decided by square cells of `reach_m`: a robot is sent when its cell touches
    the cell of one of the worker's robots, so every robot within `reach_m` goes, and a
    few up to three times as far."""
    where = [placement.worker_of(s.id) for s in states]
    cells = [_cell(s.x, s.y, reach_m) for s in states]
    own_cells: list[set[tuple[int, int]]] = [set() for _ in range(n)]
    for index, cell in zip(where, cells, strict=True):
        if index is not None and index < n and cell is not None:
            own_cells[index].add(cell)
    out = []
    for index in range(n):
        near = {
            (i + di, j + dj) for i, j in own_cells[index] for di in (-1, 0, 1) for dj in (-1, 0, 1)
        }
        sent = tuple(
            s
            for s, w, cell in zip(states, where, cells, strict=True)
            if w != index and cell in near
        )
        mine = tuple(o for rid, o in orders.items() if placement.worker_of(rid) == index)
        out.append(WorldShared(sent, mine, sum(1 for w in where if w != index)))
    return out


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

    def __len__(self) -> int:
        """How many robots are placed, on all workers."""
        return len(self._where)

    def robots_on(self, index: int) -> tuple[str, ...]:
        return tuple(sorted(self._robots[index]))
