"""How a worker steps the control periods of the robots that are due: one by one, or the
real simulation's robots together through `sim.batch.BatchedRobots`.

Either way a round is one period of every robot due, each with the view of the shared
world taken before any of them moved (as `sim.fleetrun` steps a fleet offline), so the
two ways give the same robots the same periods (to the bit with the compiled kernels).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

from service.workers.backend import SimRobot

if TYPE_CHECKING:
    from sim.batch import BatchedRobots
    from sim.robot import StepOutput
    from sim.types import Obstacle

MIN_BATCH = 8
"""Robots due together below which a batch costs more than it saves (two kernel calls and
the arrays' upkeep against the scalar continuous part, about 17 µs a robot-period)."""


class Stepper(Protocol):
    def step(
        self,
        robots: Sequence[SimRobot],
        views: Sequence[Sequence[Obstacle]],
        world_t_s: Sequence[float],
    ) -> list[StepOutput]:
        """One period of each of `robots`, robot i seeing `views[i]` and ending at world
        time `world_t_s[i]` [s]; what each period produced, in their order."""
        ...

    def settle(self, robot: SimRobot) -> None:
        """Everything the stepper holds of `robot` written back into it (before its
        checkpoint is taken)."""
        ...


class OneByOne:
    """Each robot's own `step`."""

    def step(
        self,
        robots: Sequence[SimRobot],
        views: Sequence[Sequence[Obstacle]],
        world_t_s: Sequence[float],
    ) -> list[StepOutput]:
        return [r.step(v, t) for r, v, t in zip(robots, views, world_t_s, strict=True)]

    def settle(self, robot: SimRobot) -> None:
        pass


class Batched:
    """`sim.robot.RobotSim`s stepped by one `BatchedRobots`, kept while the robots due
    stay the same (the same objects in the same order) and rebuilt when they change (a
    mission started or ended, a robot restored); fewer than `min_batch` robots, or robots
    of another kind, are stepped one by one."""

    def __init__(self, min_batch: int = MIN_BATCH, backend: str | None = None) -> None:
        self.min_batch = min_batch
        self.backend = backend
        self._batch: BatchedRobots | None = None
        self._index: dict[int, int] = {}  # id() of a robot in the batch -> its column
        self._one = OneByOne()
        self.rebuilds = 0  # batches built (a measure of how often the robots due change)

    def step(
        self,
        robots: Sequence[SimRobot],
        views: Sequence[Sequence[Obstacle]],
        world_t_s: Sequence[float],
    ) -> list[StepOutput]:
        batch = self._batch
        if batch is None or not _same(batch.robots, robots):
            batch = self._rebatch(robots)
        if batch is None:
            return self._one.step(robots, views, world_t_s)
        return batch.step(views, world_t_s)

    def settle(self, robot: SimRobot) -> None:
        i = self._index.get(id(robot))
        if i is not None and self._batch is not None:
            self._batch.settle(i)

    def release(self) -> None:
        """Write everything back and hold no robot (the next step builds a batch anew)."""
        if self._batch is not None:
            self._batch.release()
        self._batch = None
        self._index = {}

    def _rebatch(self, robots: Sequence[SimRobot]) -> BatchedRobots | None:
        from sim.batch import BatchedRobots
        from sim.robot import RobotSim

        self.release()
        if len(robots) < self.min_batch or not all(type(r) is RobotSim for r in robots):
            return None
        sims = [r for r in robots if isinstance(r, RobotSim)]
        try:
            self._batch = BatchedRobots(sims, self.backend)
        except ValueError:  # robots of other configurations: each steps on its own
            return None
        self._index = {id(r): i for i, r in enumerate(sims)}
        self.rebuilds += 1
        return self._batch


def _same(held: Sequence[object], robots: Sequence[object]) -> bool:
    return len(held) == len(robots) and all(a is b for a, b in zip(held, robots, strict=True))
