"""The margin computed when it is read (`MissionRun.defer_margin`): the same figures as
one computed every period, and the same checkpoints."""

from __future__ import annotations

import pickle

import pytest

from sim.fabmap import load_map
from sim.robot import RobotSim
from sim.scenarios import paper_mission
from sim.types import Obstacle


def _twins(n: int) -> tuple[RobotSim, RobotSim]:
    fab = load_map("paper")
    spec = paper_mission(n)
    robots = (RobotSim(spec.start, fab, seed=7), RobotSim(spec.start, fab, seed=7))
    for r in robots:
        r.start_mission(spec, f"m{n}")
    return robots


@pytest.mark.parametrize("n", [1, 3, 4])
def test_a_margin_read_now_and_then_equals_one_read_every_period(n: int) -> None:
    """Robot a's margin is read every period (the old eager figure: each read resolves
    the period's deferred one), robot b's every 37th; at b's reads, and in the
    checkpoints b takes with a margin not yet computed, the two are the same."""
    a, b = _twins(n)
    world: list[Obstacle] = []
    deferred_checkpoints = 0
    k = 0
    while a.mission_active:
        t = k * a.config.dt_s
        out = a.step(world, t)
        assert b.step(world, t) == out
        world.extend(out.spawned)
        margin_a = a.telemetry().margin_s
        if k % 37 == 0:
            assert b.telemetry().margin_s == margin_a
        if k % 211 == 0:
            run = b._nav.run
            assert run is not None
            deferred_checkpoints += run._margin_at is not None
            assert b.checkpoint() == a.checkpoint()
        k += 1
    assert not b.mission_active
    assert b.telemetry() == a.telemetry()
    assert b.leg_results() == a.leg_results()
    assert deferred_checkpoints > 0  # the case that matters was met


def test_a_checkpoint_keeps_the_margin_by_its_name_and_restores_it() -> None:
    robot, _ = _twins(1)
    for k in range(500):
        robot.step([], k * robot.config.dt_s)
    run = robot._nav.run
    assert run is not None and run._margin_at is not None  # not computed yet
    blob = robot.checkpoint()
    state = pickle.loads(blob)
    run_state = state["_nav"].__getstate__()["run"].__getstate__()[1]
    assert "margin_s" in run_state and "_margin_at" not in run_state and "_margin" not in run_state
    again = RobotSim.restore(blob, robot.fab_map)
    assert again.telemetry().margin_s == robot.telemetry().margin_s
    assert again._nav.run is not None and again._nav.run._margin_at is None


def test_setting_the_margin_drops_the_deferred_one() -> None:
    robot, _ = _twins(1)
    robot.step([], 0.0)
    run = robot._nav.run
    assert run is not None and run._margin_at is not None
    run.margin_s = -3.5
    assert run.margin_s == -3.5
    assert run.lateness_s() == 3.5
