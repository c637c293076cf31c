"""The worker pipe's contract: one definition of telemetry, and every message survives the pipe."""

from __future__ import annotations

import pickle

from service.workers.process import sample_of
from service.workers.protocol import (
    AddRobot,
    Checkpoint,
    CheckpointRec,
    ObstaclesChanged,
    StartedRec,
    StartFailedRec,
    StartMission,
    TelemetryRec,
    TelemetrySample,
)
from sim.planning import LegProblem, plan_mission
from sim.robot import RobotSim, Telemetry
from sim.scenarios import paper_mission
from sim.types import Obstacle, Pose, Rect
from sim.world import load_map


def test_the_pipes_telemetry_is_the_sims_field_for_field() -> None:
    assert tuple(TelemetrySample.__struct_fields__) == tuple(Telemetry.__slots__)
    robot = RobotSim(Pose(0, 0, 0), load_map("paper"))
    tel = robot.telemetry()
    sample = sample_of(tel)
    assert all(getattr(sample, f) == getattr(tel, f) for f in Telemetry.__slots__)


def test_commands_and_records_survive_the_pipe() -> None:
    spec = paper_mission(4)
    plan = plan_mission(spec)
    robot = RobotSim(spec.start, load_map("paper"))
    obstacle = Obstacle("o-1", Rect(1, 2, 0.5, 1.0, 0.0, "obstacle"), 3.0, 8.0)
    messages = [
        AddRobot("r1", Pose(1, 2, 3)),
        StartMission("r1", "m-1", spec, plan),
        ObstaclesChanged(added=(obstacle,), removed=("o-0",)),
        TelemetryRec("r1", 7, sample_of(robot.telemetry()), 3),
        CheckpointRec("r1", Checkpoint(7, 0.07, robot.checkpoint())),
        StartedRec("r1", "m-1", 1.5, 7, spec.start, None),
        StartFailedRec("r1", "m-1", "no", (LegProblem(2, "waypoints[1]", "too short", 50.0),)),
    ]
    for msg in messages:
        again = pickle.loads(pickle.dumps(msg, pickle.HIGHEST_PROTOCOL))
        assert type(again) is type(msg)
        if not isinstance(msg, CheckpointRec | StartMission):
            assert again == msg
    started = pickle.loads(pickle.dumps(messages[1]))
    assert started.plan.deadline_s == plan.deadline_s
