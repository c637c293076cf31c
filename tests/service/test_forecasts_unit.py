"""The forecast's service side without the service: where a running mission is, and the
chain of a robot's schedule draw by draw."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.fleet.forecasts import Forecaster, Step, blocked_of, progress_of, seed_of
from service.store.records import EventRecord
from service.workers.protocol import TelemetrySample
from service.workers.sim import REAL_SIM
from sim.forecast import Blocked, Progress, forecast
from sim.obstacle_model import ObstacleModel
from sim.planning import MissionPlan, plan_mission
from sim.types import MissionSpec, Pose, Waypoint
from sim.zones import ZoneGrid

FAB = REAL_SIM.load_map("paper")
MODEL = ObstacleModel.learn(ZoneGrid.of_map(FAB), {}, [])


def plan(start: tuple[float, float], *to: tuple[float, float, float]) -> MissionPlan:
    return plan_mission(
        MissionSpec(Pose(*start, 0.0), tuple(Waypoint(x, y, 0.0, d) for x, y, d in to))
    )


def sample(leg: int | None, x: float, y: float, v: float, t_s: float | None) -> TelemetrySample:
    return TelemetrySample("m-1", t_s, x, y, 0.0, v, 0.0, 0.0, v, v, "tracking", leg, 10.0, 0.0)


def test_a_running_mission_is_where_its_robot_is_along_the_leg_it_reports() -> None:
    p = plan((90.0, 0.0), (110.0, 0.0, 30.0), (130.0, 0.0, 30.0))
    # on leg 2, 0.3 m off the line (a bypass, say): 7 m along it
    assert progress_of(p, sample(2, 117.0, 0.3, 1.2, 40.0), 41.0) == Progress(1, 7.0, 1.2, 40.0)
    assert progress_of(p, sample(1, 80.0, 0.0, 0.0, 1.0), 1.0).s_m == 0.0  # clipped to the leg
    # no sample of this mission yet: from the leg's start, at the time it has run
    assert progress_of(p, None, 3.0) == Progress(0, 0.0, 0.0, 3.0)
    assert progress_of(p, sample(None, 95.0, 0.0, 1.0, math.nan), 2.0) == Progress(0, 0.0, 0.0, 2.0)


def _event(t_s: float, kind: str, **data: object) -> EventRecord:
    return EventRecord("m-1", "r-1", t_s, "", kind, dict(data))


def _detected(t_s: float, x: float, cause: str = "obstacle:o-1", leg: int = 2) -> EventRecord:
    return _event(
        t_s, "obstacle_detected", leg=leg, distance_m=3.3, speed_mps=1.1, stop_in_m=2.3,
        cause=cause, x=x, y=0.0,
    )  # fmt: skip


def test_the_obstacle_a_running_mission_deals_with_is_the_last_one_not_yet_cleared() -> None:
    p = plan((90.0, 0.0), (110.0, 0.0, 30.0), (130.0, 0.0, 30.0))
    now = Progress(1, 6.0, 0.0, 50.0)
    first = [_detected(20.0, 112.0), _event(24.0, "obstacle_action", leg=2, action="wait")]
    first.append(_event(30.0, "obstacle_cleared", action="wait", delay_s=8.0, seen=[]))
    # braking for the second: not decided yet; then waiting for it
    braking = [*first, _detected(44.0, 113.5)]
    assert blocked_of(p, now, braking) == Progress(
        1, 6.0, 0.0, 50.0, Blocked(44.0, 3.5, 1.1, 113.5, 0.0, None)
    )
    waiting = [*braking, _event(48.0, "obstacle_action", leg=2, action="wait")]
    got = blocked_of(p, now, waiting).blocked
    assert got is not None and got.action == "wait" and got.since_s == 44.0
    bypassing = [*braking, _event(48.0, "obstacle_action", leg=2, action="bypass_left")]
    got = blocked_of(p, now, bypassing).blocked
    assert got is not None and got.action == "bypass_left"
    # none: every one cleared, a robot met, one on another leg
    assert blocked_of(p, now, first) == now
    assert blocked_of(p, now, [*bypassing, first[-1]]) == now
    assert blocked_of(p, now, [_detected(44.0, 113.5, cause="robot:r-2")]) == now
    assert blocked_of(p, now, [_detected(44.0, 93.5, leg=1)]) == now
    assert blocked_of(p, now, []) == now


def test_a_mission_starts_in_each_draw_when_the_one_ahead_ends_in_that_draw() -> None:
    first = plan((50.0, 50.0), (70.0, 25.0, 40.0))
    second = plan((70.0, 25.0), (50.0, 50.0, 40.0))
    fc = Forecaster(FAB, lambda: MODEL, 500)
    ahead, behind = fc.chain(
        100.0,
        [
            Step("a", "ka", first, 140.0, 100.0),  # due at its planned end
            Step("b", "kb", second, 180.0, 140.0),  # starts at 140 on the schedule
        ],
    )
    alone = forecast(first, FAB, MODEL, deadline_s=40.0, samples=500, seed=seed_of("ka"))
    assert ahead.p_late == alone.p_late  # the first mission's draws are its own
    expected = forecast(
        second,
        FAB,
        MODEL,
        deadline_s=40.0,
        start_delay_s=100.0 + ahead.end_s - 140.0,
        samples=500,
        seed=seed_of("kb"),
    )
    np.testing.assert_array_equal(behind.end_s, expected.end_s)
    # where the one ahead ended late, the one behind is late more often, draw by draw
    late_ahead = ahead.lateness_s > 0.1
    late_behind = behind.lateness_s > 0.1
    assert late_ahead.any() and late_behind[late_ahead].mean() > late_behind[~late_ahead].mean()
    assert (
        behind.p_late
        > forecast(second, FAB, MODEL, deadline_s=40.0, samples=500, seed=seed_of("kb")).p_late
    )


def test_a_seed_is_the_same_in_every_process() -> None:
    assert seed_of("abc") == 891568578  # crc32, not the per-process str hash
    assert seed_of("abc") != seed_of("abd")
    one = Step("a", "k", plan((50.0, 50.0), (70.0, 25.0, 40.0)), 40.0, 0.0)
    with pytest.raises(ValueError, match="samples"):
        Forecaster(FAB, lambda: MODEL, 0).chain(0.0, [one])
