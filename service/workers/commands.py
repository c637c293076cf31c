"""The backend's commands as protocol messages to the shard of each robot: one class for
the backends that differ only in how a message reaches a shard (`_send`): a host's queue
(`ShardedBackend`, the pool and Ray) or a slot's inbox (`InProcessBackend`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from service.workers.backend import Placement, worlds_for
from service.workers.protocol import (
    AddRobot,
    CancelMission,
    Checkpoint,
    Command,
    ObstaclesChanged,
    RemoveRobot,
    ResetRobot,
    RestoreRobot,
    StartMission,
    TrafficOrder,
)

if TYPE_CHECKING:
    from sim.planning import MissionPlan
    from sim.shared import RobotState
    from sim.types import MissionSpec, Pose


class ShardCommands:
    """`WorkerBackend`'s commands over `_placement` and `_shards` shards; a subclass gives
    `_send`."""

    _placement: Placement

    @property
    def _shards(self) -> int:
        """How many shards there are now (none before the backend starts)."""
        raise NotImplementedError

    def _send(self, index: int, cmd: Command) -> None:
        raise NotImplementedError

    def _to_robot(self, robot_id: str, cmd: Command) -> None:
        index = self._placement.worker_of(robot_id)
        if index is not None:
            self._send(index, cmd)

    def add_robot(self, robot_id: str, pose: Pose) -> int:
        index = self._placement.place(robot_id)
        self._send(index, AddRobot(robot_id, pose))
        return index

    def restore_robot(self, robot_id: str, checkpoint: Checkpoint, mission_id: str | None) -> None:
        self._to_robot(robot_id, RestoreRobot(robot_id, checkpoint, mission_id))

    def reset_robot(self, robot_id: str, pose: Pose) -> None:
        self._to_robot(robot_id, ResetRobot(robot_id, pose))

    def remove_robot(self, robot_id: str) -> None:
        index = self._placement.remove(robot_id)
        if index is not None:
            self._send(index, RemoveRobot(robot_id))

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
        alone = others == 0 and len(self._placement) == 1
        self._to_robot(
            robot_id,
            StartMission(robot_id, mission_id, spec, plan, deadline_world_s, at_world_s, alone),
        )

    def cancel_mission(self, robot_id: str, mission_id: str | None) -> None:
        self._to_robot(robot_id, CancelMission(robot_id, mission_id))

    def change_obstacles(self, change: ObstaclesChanged) -> None:
        for index in range(self._shards):
            self._send(index, change)

    def share_world(
        self, states: tuple[RobotState, ...], orders: Mapping[str, TrafficOrder]
    ) -> None:
        worlds = worlds_for(self._placement, self._shards, states, orders)
        for index in range(self._shards):
            self._send(index, worlds[index])
