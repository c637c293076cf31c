"""A stand-in for the simulation, for unit tests of the worker pool's mechanics only.

It drives straight lines at a constant speed, so that tests of restarts, checkpoints and
record de-duplication do not depend on the dynamics. Every end-to-end test runs the real
simulation instead.
"""

from __future__ import annotations

import math
import pickle
from dataclasses import dataclass, field
from typing import Any

from sim.events import LegCompleted, MissionCompleted, NavEvent
from sim.geometry import RectSet
from sim.shared import RobotState
from sim.types import Obstacle, Pose, Rect


@dataclass(frozen=True)
class FakeConfig:
    dt_s: float = 0.01


@dataclass(frozen=True)
class FakeTelemetry:
    mission_id: str | None
    t_s: float | None
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    omega: float
    speed_mps: float
    v_ref_mps: float
    mode: str
    leg: int | None
    margin_s: float | None
    lateness_s: float | None


@dataclass
class FakeOut:
    events: list[NavEvent] = field(default_factory=list)
    spawned: list[Obstacle] = field(default_factory=list)


class FakeMap:
    name = "fake"
    bounds = (-10.0, -10.0, 200.0, 100.0)
    fixtures: tuple[Any, ...] = ()
    # nothing in the way: one wall far off the floor (the forecast asks the map for room)
    rects = RectSet.from_rects((Rect(1e4, 1e4, 1.0, 1.0, kind="wall"),))

    def is_free(self, x: float, y: float, margin: float = 0.0) -> bool:
        return True

    def segment_is_free(self, p0: Any, p1: Any, half_width_m: float = 0.0) -> bool:
        return True

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "bounds": list(self.bounds), "fixtures": []}


@dataclass
class FakePlan:
    deadline_s: float
    margin_start_s: float
    legs: tuple[Any, ...] = ()


class FakeRobot:
    SPEED = 2.0  # [m/s]

    def __init__(self, pose: Pose) -> None:
        self.config = FakeConfig()
        self.x, self.y, self.theta = pose.x, pose.y, pose.theta
        self.t = 0.0
        self.mission: str | None = None
        self.legs: list[tuple[float, float]] = []
        self.leg = 0
        self.deadline = 0.0
        self.active = False

    def pose(self) -> Pose:
        return Pose(self.x, self.y, self.theta)

    @property
    def mission_active(self) -> bool:
        return self.active

    @property
    def moving(self) -> bool:
        return self.active

    def start_mission(
        self, spec: Any, mission_id: str, plan: Any = None, deadline_s: float | None = None
    ) -> FakePlan:
        from sim.planning import on_schedule, plan_mission

        plan = plan if plan is not None else plan_mission(spec)
        if deadline_s is not None:
            plan = on_schedule(plan, deadline_s)
        self.mission = mission_id
        self.legs = [(w.x, w.y) for w in spec.waypoints]
        self.leg = 0
        self.t = 0.0
        self.deadline = plan.deadline_s
        self.active = True
        return plan  # type: ignore[return-value]

    def cancel(self) -> None:
        self.active = False

    def step(self, obstacles: Any, world_t_s: float) -> FakeOut:
        out = FakeOut()
        dt = self.config.dt_s
        tx, ty = self.legs[self.leg]
        d = math.hypot(tx - self.x, ty - self.y)
        step = self.SPEED * dt
        self.t += dt
        if d <= step:
            self.x, self.y = tx, ty
            out.events.append(LegCompleted(self.t, self.leg + 1, self.t, self.t, 0.0))
            self.leg += 1
            if self.leg == len(self.legs):
                self.active = False
                out.events.append(MissionCompleted(self.t, 0.0, (), ()))
        else:
            self.x += (tx - self.x) / d * step
            self.y += (ty - self.y) / d * step
        return out

    def mission_time(self) -> float | None:
        return self.t if self.mission else None

    def telemetry(self) -> FakeTelemetry:
        return FakeTelemetry(
            self.mission,
            self.t if self.mission else None,
            self.x,
            self.y,
            self.theta,
            0.0,
            0.0,
            0.0,
            self.SPEED if self.active else 0.0,
            self.SPEED if self.active else 0.0,
            "following" if self.active else "done",
            self.leg + 1 if self.active else None,
            self.deadline - self.t if self.mission else None,
            0.0 if self.mission else None,
        )

    def shared_state(self, robot_id: str, world_t_s: float, eta: Any = None) -> RobotState:
        return RobotState(robot_id, self.x, self.y, self.theta, 0.0, world_t_s)

    def set_traffic(self, order: Any, standing: frozenset[str] = frozenset()) -> None:
        pass

    def checkpoint(self) -> bytes:
        return pickle.dumps(self.__dict__)

    @classmethod
    def restore(cls, blob: bytes, fab_map: Any) -> FakeRobot:
        robot = cls.__new__(cls)
        robot.__dict__.update(pickle.loads(blob))
        return robot


class FakeSim:
    """The stand-in as a worker's `SimBackend`."""

    def new_robot(self, pose: Pose, fab_map: Any) -> FakeRobot:
        return FakeRobot(pose)

    def restore_robot(self, blob: bytes, fab_map: Any) -> FakeRobot:
        return FakeRobot.restore(blob, fab_map)

    def load_map(self, name: str) -> FakeMap:
        return FakeMap()


fake_sim = FakeSim()


class StuckSim(FakeSim):
    """The stand-in whose map never finishes loading: a worker busy for good (a long turn,
    a step that hangs) that reads none of its pipes. Loading writes the worker's pid to
    the file named by the map name, so that a test knows when the worker is stuck."""

    def load_map(self, name: str) -> FakeMap:
        import os
        import threading
        from pathlib import Path

        Path(name).write_text(str(os.getpid()))
        threading.Event().wait()
        raise AssertionError("unreachable")


stuck_sim = StuckSim()
