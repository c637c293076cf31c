"""The worker pipe's contract: one definition of telemetry, and every message survives the pipe."""

from __future__ import annotations

import pickle
import signal
from multiprocessing import Pipe

from service.clock import WorldClock
from service.workers.loop import routine, worker_main
from service.workers.process import WorkerConfig, sample_of
from service.workers.protocol import (
    AddRobot,
    Checkpoint,
    CheckpointRec,
    EventRec,
    ObstaclesChanged,
    RobotStateRec,
    StartedRec,
    StartFailedRec,
    StartMission,
    StatsRec,
    Stop,
    TelemetryRec,
    TelemetrySample,
)
from service.workers.sim import REAL_SIM
from sim.fabmap import load_map
from sim.planning import LegProblem, plan_mission
from sim.robot import RobotSim, Telemetry
from sim.scenarios import paper_mission
from sim.types import Obstacle, Pose, Rect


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
        StartMission("r1", "m-1", spec, plan, 180.0, 0.0),
        ObstaclesChanged(added=(obstacle,), removed=("o-0",)),
        TelemetryRec("r1", 7, sample_of(robot.telemetry()), 3),
        CheckpointRec("r1", Checkpoint(7, 0.07, robot.checkpoint())),
        StartedRec("r1", "m-1", 1.5, 7, spec.start, None),
        StartFailedRec("r1", "m-1", "no", (LegProblem(2, "waypoints[1]", "too short", 50.0),)),
        StatsRec(100, 2, 0.25),
    ]
    for msg in messages:
        again = pickle.loads(pickle.dumps(msg, pickle.HIGHEST_PROTOCOL))
        assert type(again) is type(msg)
        if not isinstance(msg, CheckpointRec | StartMission):
            assert again == msg
    started = pickle.loads(pickle.dumps(messages[1]))
    assert started.plan.deadline_s == plan.deadline_s


def test_only_telemetry_checkpoints_and_stats_wait_for_the_next_send() -> None:
    robot = RobotSim(Pose(0, 0, 0), load_map("paper"))
    tel = TelemetryRec("r1", 7, sample_of(robot.telemetry()), 3)
    ckpt = CheckpointRec("r1", Checkpoint(7, 0.07, robot.checkpoint()))
    assert routine([tel, ckpt, StatsRec(1, 0, 0.0)])
    assert not routine([tel, EventRec("r1", 7, "m-1", 0.07, "arrived", {})])
    assert not routine([StartFailedRec("r1", "m-1", "no")])


def test_a_stopping_worker_sends_what_was_left() -> None:
    cmd_recv, cmd_send = Pipe(duplex=False)
    out_recv, out_send = Pipe(duplex=False)
    config = WorkerConfig(0, "paper", WorldClock.start(1.0), 10.0, 10.0, 1.0, (1.0,))
    # Both commands are read in the same turn: the robot's first telemetry and checkpoint
    # are still pending when the loop stops.
    cmd_send.send(AddRobot("r1", Pose(1.0, 1.0, 0.0)))
    cmd_send.send(Stop())
    sigint = signal.getsignal(signal.SIGINT)  # the worker ignores Ctrl-C: restored after
    try:
        worker_main(config, cmd_recv, out_send, REAL_SIM)  # returns once it read Stop
    finally:
        signal.signal(signal.SIGINT, sigint)
    records = []
    try:
        while True:
            records.extend(out_recv.recv())
    except EOFError:  # the worker closed its end when it stopped
        pass
    assert [type(r) for r in records] == [TelemetryRec, CheckpointRec, RobotStateRec]
    assert all(r.robot_id == "r1" for r in records)
