"""The real simulation as a worker's `SimBackend`: `sim.robot.RobotSim` on a `sim.fabmap` map."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sim.fabmap import FabMap
    from sim.robot import RobotSim
    from sim.types import Pose


class RealSim:
    """Robots seeded 0, as `ontime simulate` seeds them, so that a mission run here and
    offline sees the same sensor noise and ends with the same lateness."""

    def new_robot(self, pose: Pose, fab_map: FabMap) -> RobotSim:
        from sim.robot import RobotSim

        return RobotSim(pose, fab_map, seed=0)

    def restore_robot(self, blob: bytes, fab_map: FabMap) -> RobotSim:
        from sim.robot import RobotSim

        return RobotSim.restore(blob, fab_map)

    def load_map(self, name: str) -> FabMap:
        from sim.fabmap import load_map

        return load_map(name)


REAL_SIM = RealSim()
