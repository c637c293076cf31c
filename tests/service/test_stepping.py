"""A worker's robots stepped as one batch are the robots stepped one by one."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import pytest

from service.clock import ManualClock
from service.workers.process import Worker, WorkerConfig
from service.workers.protocol import (
    AddRobot,
    CancelMission,
    CheckpointRec,
    EventRec,
    RobotStateRec,
    StartMission,
    TelemetryRec,
    TrafficOrder,
    WorldShared,
)
from service.workers.sim import REAL_SIM
from service.workers.stepping import Batched, OneByOne
from sim.batch import numba_available
from sim.fabmap import load_map
from sim.planning import plan_mission
from sim.robot import RobotSim
from sim.types import Disturbance, MissionSpec, Pose, Waypoint

FAB = load_map("open")
N = 10
WORLD_S = 28.0  # [s] each robot 10 m out and back, and some waiting


def _specs() -> list[MissionSpec]:
    """Lanes 1.4 m apart (each robot sees its neighbours), out 10 m east and back; every
    third robot meets an obstacle ahead of it that it waits for or passes."""
    out = []
    for i in range(N):
        x, y = -140.0, -136.0 + 1.4 * i
        wps = (Waypoint(x + 10.0, y, 0.0, 13.0), Waypoint(x, y, 0.0, 13.0))
        dist = (Disturbance(2.0, 0.6, 0.6, 4.0, ahead_m=3.0),) if i % 3 == 0 else ()
        out.append(MissionSpec(Pose(x, y, 0.0), wps, "asap", dist))
    return out


def _run(stepper: OneByOne | Batched, late_s: float = 0.0) -> list[object]:
    """The records of the fleet above run by one worker whose robots step with `stepper`;
    `late_s` [s]: the world clock jumps that far ahead once, so the worker catches up."""
    clock = ManualClock()
    config = WorkerConfig(0, "open", clock, 10.0, 10.0, 1.0, (0.0, 0.5))
    worker = Worker(config, REAL_SIM, FAB)
    worker.stepper = stepper
    specs = _specs()
    for i, spec in enumerate(specs):
        worker.handle(AddRobot(f"r{i}", spec.start))
    for i, spec in enumerate(specs):
        worker.handle(StartMission(f"r{i}", f"m{i}", spec, plan_mission(spec), 60.0, 0.0))
    # the traffic rules saw every route and hold no robot
    orders = tuple(TrafficOrder(f"r{i}", None, (), 0.005) for i in range(N))
    worker.handle(WorldShared((), orders, 0))
    records: list[object] = list(worker.take_output())
    if late_s:
        clock.advance(late_s)
    while clock.now() < WORLD_S:
        clock.advance(0.01)
        worker.step_due()
        records.extend(worker.take_output())
    return records


def _key(rec: object) -> object:
    """What a record says, its wall times left out (they differ from run to run)."""
    if isinstance(rec, TelemetryRec):
        return ("tel", rec.robot_id, rec.k, rec.telemetry, rec.flags)
    if isinstance(rec, EventRec):
        return ("ev", rec.robot_id, rec.k, rec.mission_id, rec.t_s, rec.kind, rec.data)
    if isinstance(rec, CheckpointRec):
        robot = pickle.loads(rec.checkpoint.blob)
        return ("ckpt", rec.robot_id, rec.checkpoint.k, rec.checkpoint.world_t_s, robot)
    if isinstance(rec, RobotStateRec):
        return ("state", rec.robot_id, rec.k, rec.state)
    return rec


@pytest.mark.skipif(not numba_available(), reason="the compiled kernels need numba")
def test_a_batch_of_robots_gives_the_records_of_the_robots_one_by_one() -> None:
    one = _run(OneByOne())
    batched = Batched(2, "numba")
    many = _run(batched)
    assert batched.rebuilds >= 1
    kinds = {type(r).__name__ for r in one}
    assert {"TelemetryRec", "EventRec", "CheckpointRec", "RobotStateRec"} <= kinds
    events = [r.kind for r in one if isinstance(r, EventRec)]
    assert "obstacle_detected" in events  # the lasers and the navigator had work to do
    # the compiled kernels do the scalar code's arithmetic: the same records, to the bit,
    # the checkpoints (each robot's filters and noise written back before it) included
    assert [_key(r) for r in many if not isinstance(r, CheckpointRec)] == [
        _key(r) for r in one if not isinstance(r, CheckpointRec)
    ]
    ck_one = [r for r in one if isinstance(r, CheckpointRec)]
    ck_many = [r for r in many if isinstance(r, CheckpointRec)]
    assert [(c.robot_id, c.checkpoint.k) for c in ck_many] == [
        (c.robot_id, c.checkpoint.k) for c in ck_one
    ]
    for a, b in zip(ck_one, ck_many, strict=True):
        ra, rb = pickle.loads(a.checkpoint.blob), pickle.loads(b.checkpoint.blob)
        # the tracking error (read offline only, never by a worker) is CPython's hypot in
        # one, the C library's in the other: at most an ulp apart
        assert math.isclose(ra["_track_err"], rb["_track_err"], rel_tol=4e-16, abs_tol=1e-300)
        rb["_track_err"] = ra["_track_err"]
        assert pickle.dumps(rb) == pickle.dumps(ra)


def test_the_numpy_kernels_give_the_same_fleet_within_rounding() -> None:
    one = _run(OneByOne())
    many = _run(Batched(2, "numpy"))
    tel_one = [r for r in one if isinstance(r, TelemetryRec)]
    tel_many = [r for r in many if isinstance(r, TelemetryRec)]
    assert [(r.robot_id, r.k) for r in tel_many] == [(r.robot_id, r.k) for r in tel_one]
    for a, b in zip(tel_one, tel_many, strict=True):
        assert a.telemetry.mode == b.telemetry.mode
        for f in ("x", "y", "theta"):
            assert math.isclose(getattr(a.telemetry, f), getattr(b.telemetry, f), abs_tol=1e-9)
    kinds = [(r.robot_id, r.kind) for r in one if isinstance(r, EventRec)]
    assert [(r.robot_id, r.kind) for r in many if isinstance(r, EventRec)] == kinds


@pytest.mark.skipif(not numba_available(), reason="the compiled kernels need numba")
def test_a_late_worker_catches_up_in_rounds_as_it_steps_on_time() -> None:
    """A worker 3 s behind steps every robot period by period, in rounds of one period
    each, until all are due no more: the same records as on time (the robots started at
    world time 0 either way)."""
    on_time = _run(Batched(2, "numba"))
    late = _run(Batched(2, "numba"), late_s=3.0)
    # which periods publish is decided on wall time, so it differs; where both published,
    # the robots' states are the same, and so are their events
    # (the last record of a period: the first period has those of the robot's start too)
    late_tel = {(r.robot_id, r.k): r.telemetry for r in late if isinstance(r, TelemetryRec)}
    on_tel = {(r.robot_id, r.k): r.telemetry for r in on_time if isinstance(r, TelemetryRec)}
    both = [key for key in on_tel if key in late_tel and key[1] > 0]
    assert len({rid for rid, _ in both}) == N and len(both) > 5 * N
    assert all(late_tel[key] == on_tel[key] for key in both)
    assert [_key(r) for r in late if isinstance(r, EventRec)] == [
        _key(r) for r in on_time if isinstance(r, EventRec)
    ]


def test_a_batch_takes_only_the_real_simulations_robots_and_enough_of_them() -> None:
    fab = FAB
    robots = [RobotSim(Pose(-140.0, -136.0 + 1.4 * i, 0.0), fab, seed=0) for i in range(3)]
    stepper = Batched(4)
    stepper.step(robots, [()] * 3, [0.01] * 3)
    assert stepper.rebuilds == 0  # three robots: each on its own
    stepper.step([*robots, RobotSim(Pose(-140.0, -131.8, 0.0), fab, seed=0)], [()] * 4, [0.01] * 4)
    assert stepper.rebuilds == 1


def test_a_worker_batches_unless_its_config_says_zero() -> None:
    def worker(n: int) -> Worker:
        config = WorkerConfig(0, "open", ManualClock(), 10.0, 10.0, 1.0, (0.0,), n)
        return Worker(config, REAL_SIM, FAB)

    assert isinstance(worker(8).stepper, Batched) and worker(8).stepper.min_batch == 8
    assert isinstance(worker(0).stepper, OneByOne)


def _served(tmp_path: Path, batch_min_robots: int) -> list[object]:
    """The platoon against two oncoming robots (`aisle_specs`) through the service in
    process on two workers and the test's clock: each mission's status, lateness and the
    yields each robot was given (its delays' causes)."""
    from cli.benchmarks.traffic import aisle_specs
    from tests.service.inprocess import InProcessService

    spec = aisle_specs()["platoon"]
    tmp_path.mkdir()
    svc = InProcessService(tmp_path, workers=2, batch_min_robots=batch_min_robots)
    try:
        for robot in spec.robots:
            pose = {"x": robot.start.x, "y": robot.start.y, "theta": robot.start.theta}
            assert svc.http.post("/robots", json={"id": robot.id, "pose": pose}).status_code == 201
        ids = []
        for m in spec.missions:
            wps = [{"x": w.x, "y": w.y, "theta": w.theta, "duration_s": w.duration_s}
                   for w in m.waypoints]  # fmt: skip
            r = svc.http.post("/missions", json={"robot_id": m.robot_id, "waypoints": wps})
            assert r.status_code == 201, r.text
            ids.append(r.json()["id"])
        for _ in range(600):
            for _ in range(10):
                svc.advance(0.1)
            got = [svc.http.get(f"/missions/{i}").json() for i in ids]
            if all(g["status"] == "completed" for g in got):
                break
        steppers = [slot.worker.stepper for slot in svc.backend._slots]
        batches = sum(st.rebuilds for st in steppers if isinstance(st, Batched))
        assert (batches > 0) == (batch_min_robots > 0)
        return [
            (g["status"], g["lateness_s"], [(c["cause"], c["delay_s"]) for c in g["causes"]])
            for g in got
        ]
    finally:
        svc.close()


def test_a_served_fleet_is_as_late_batched_as_one_by_one(tmp_path: Path) -> None:
    """The platoon and the oncoming pair through the service: batched (robots due together
    from two of them) the same statuses, lateness and causes as one by one, to the bit."""
    one = _served(tmp_path / "one", 0)
    many = _served(tmp_path / "many", 2)
    assert [s for s, _, _ in one] == ["completed"] * 5
    assert sum(late for _, late, _ in one) > 60.0  # the aisle made them wait
    assert many == one


def test_robots_ahead_wait_for_those_behind_so_that_a_round_steps_them_all_together() -> None:
    clock = ManualClock()
    config = WorkerConfig(0, "open", clock, 10.0, 10.0, 1.0, (0.0, 0.5))
    worker = Worker(config, REAL_SIM, FAB)
    batched = Batched(2, "numpy")
    worker.stepper = batched
    specs = _specs()[:4]
    for i, spec in enumerate(specs):
        worker.handle(AddRobot(f"r{i}", spec.start))
        worker.handle(StartMission(f"r{i}", f"m{i}", spec, plan_mission(spec), 60.0, 0.0))
    orders = tuple(TrafficOrder(f"r{i}", None, (), 0.005) for i in range(4))
    worker.handle(WorldShared((), orders, 0))
    ahead = worker.robots["r0"]
    ahead.world_t += 0.01  # started a period later, while the others were late
    clock.advance(0.05)
    worker.step_due()
    ends = {round(r.world_t, 9) for r in worker.robots.values()}
    assert ends == {0.05}  # caught up together, the one ahead waiting a round
    assert ahead.k == 4 and worker.robots["r1"].k == 5
    rebuilds = batched.rebuilds
    for _ in range(20):
        clock.advance(0.01)
        worker.step_due()
    assert batched.rebuilds == rebuilds  # the same robots in every round since


def test_the_robots_stepped_are_those_moving_as_commands_and_steps_change_them() -> None:
    """The worker keeps each robot's `moving` between commands: at every period it steps
    exactly the robots whose simulation says they move, as missions start, are cancelled
    (the robot brakes, then stands) and end."""
    clock = ManualClock()
    worker = Worker(WorkerConfig(0, "open", clock, 10.0, 10.0, 1.0, (0.0, 0.5)), REAL_SIM, FAB)
    starts = [Pose(-140.0, -136.0 + 1.4 * i, 0.0) for i in range(3)]
    for i, pose in enumerate(starts):
        worker.handle(AddRobot(f"r{i}", pose))

    def start(i: int, length_m: float, duration_s: float) -> None:
        p = starts[i]
        spec = MissionSpec(p, (Waypoint(p.x + length_m, p.y, 0.0, duration_s),))
        now = clock.now()
        worker.handle(StartMission(f"r{i}", f"m{i}", spec, plan_mission(spec), now + 60, now))
        # the traffic rules saw its route and hold no robot
        orders = tuple(TrafficOrder(f"r{j}", None, (), now) for j in range(3))
        worker.handle(WorldShared((), orders, 0))

    commands = {50: lambda: start(0, 10.0, 12.0), 80: lambda: start(1, 2.0, 6.0)}
    commands[300] = lambda: worker.handle(CancelMission("r0", None))
    stepped_by = {f"r{i}": 0 for i in range(3)}
    for period in range(1500):
        if period in commands:
            commands[period]()
        moving = {rid for rid, r in worker.robots.items() if r.sim.moving}
        before = {rid: r.k for rid, r in worker.robots.items()}
        clock.advance(0.01)
        worker.step_due()
        worker.take_output()
        stepped = {rid for rid, r in worker.robots.items() if r.k != before[rid]}
        assert stepped == moving, period
        for rid in stepped:
            stepped_by[rid] += 1
    r0, r1 = worker.robots["r0"].sim, worker.robots["r1"].sim
    assert not r0.mission_active and not r0.moving and not r1.moving
    assert r1.leg_results() and r1.leg_results()[-1]["actual_end_s"] > 0  # it completed
    assert 250 < stepped_by["r0"] < 600  # started, cancelled after 2.5 s, braked to rest
    assert 350 < stepped_by["r1"] < 700  # a 6 s mission and its end
    assert stepped_by["r2"] == 0  # never given one
