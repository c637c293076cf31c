"""The forecast's service side without the service: where a running mission is, and the
chain of a robot's schedule draw by draw."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.fleet.forecasts import Forecaster, Step, progress_of, seed_of
from service.workers.protocol import TelemetrySample
from service.workers.sim import REAL_SIM
from sim.forecast import Progress, forecast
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
