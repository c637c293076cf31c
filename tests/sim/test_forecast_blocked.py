"""The forecast of a mission whose robot deals with an obstacle now (waiting for it,
braking for it, bypassing it): the full simulation is stopped there, and the forecast from
that moment must end where the simulation ends; without the obstacle it would not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.events import ObstacleAction, ObstacleDetected
from sim.fabmap import FabMap, load_map
from sim.forecast import Blocked, Progress, forecast
from sim.obstacle_model import ObstacleModel
from sim.planning import MissionPlan, plan_mission
from sim.runner import RunResult, simulate
from sim.types import Disturbance, MissionSpec, Pose, Waypoint
from sim.zones import ZoneGrid

PAPER = load_map("paper")
OPEN = load_map("open")


def _spec(
    start: tuple[float, float], end: tuple[float, float, float], life_s: float
) -> MissionSpec:
    return MissionSpec(
        Pose(*start, 0.0),
        (Waypoint(end[0], end[1], 0.0, end[2]),),
        "asap",
        (Disturbance(0.0, 0.8, 0.8, life_s, 3.0, at_m=20.0),),
    )


def _along(plan: MissionPlan, x: float, y: float) -> float:
    lp = plan.legs[0]
    h = lp.heading_rad
    return (x - lp.start.x) * math.cos(h) + (y - lp.start.y) * math.sin(h)


def _progress_at(result: RunResult, after_s: float) -> tuple[Progress, str]:
    """Where the simulated robot is `after_s` after it detected the obstacle, as the
    service tells it (its telemetry and its events), and its mode then."""
    plan = result.plan
    seen = next(e for e in result.events if isinstance(e, ObstacleDetected))
    tau = seen.t_s + after_s
    acted = [e for e in result.events if isinstance(e, ObstacleAction) and e.t_s <= tau]
    tl = result.timeline
    k = int(np.argmin(np.abs(np.array(tl["t_s"]) - tau)))
    decided = acted[-1].action if acted else None
    assert decided != "yield"
    blocked = Blocked(
        seen.t_s, _along(plan, seen.x, seen.y), seen.speed_mps, seen.x, seen.y, decided
    )
    progress = Progress(
        0, _along(plan, tl["x"][k], tl["y"][k]), tl["speed_mps"][k], tl["t_s"][k], blocked
    )
    return progress, tl["mode"][k]


def _lateness(fab_map: FabMap, plan: MissionPlan, progress: Progress, life_s: float) -> float:
    """[s] the forecast's median lateness from `progress`, in a fab where nothing else
    steps in and an obstacle stays `life_s` (a log-normal as narrow as a constant)."""
    model = ObstacleModel.known(ZoneGrid.of_map(fab_map), 0.0, life_s, 1e-6)
    return forecast(plan, fab_map, model, progress=progress, samples=50).lateness_p50_s


@pytest.mark.parametrize(
    ("fab_map", "start", "end", "life_s", "after_s", "mode"),
    [
        # in the paper's aisle there is no room to pass: 15 s into the wait for one of 40 s
        (PAPER, (50.0, 50.0), (90.0, 0.0, 55.0), 40.0, 15.0, "waiting"),
        # in the open, braking for one of 60 s that it will then bypass
        (OPEN, (0.0, 0.0), (60.0, 0.0, 50.0), 60.0, 1.5, "stopping"),
        # the same, 8 s into the bypass (4.3 s after it turned aside)
        (OPEN, (0.0, 0.0), (60.0, 0.0, 50.0), 60.0, 8.0, "bypassing"),
    ],
    ids=["waiting in the aisle", "braking before a bypass", "bypassing"],
)
def test_a_forecast_made_before_an_obstacle_ends_where_the_full_simulation_does(
    fab_map: FabMap,
    start: tuple[float, float],
    end: tuple[float, float, float],
    life_s: float,
    after_s: float,
    mode: str,
) -> None:
    spec = _spec(start, end, life_s)
    result = simulate(spec, fab_map)
    assert result.final_lateness_s > 5.0  # late: the obstacle is what makes it late
    progress, now = _progress_at(result, after_s)
    assert now == mode
    plan = plan_mission(spec)
    assert _lateness(fab_map, plan, progress, life_s) == pytest.approx(
        result.final_lateness_s, abs=1.0
    )
    unaware = Progress(progress.leg, progress.s_m, progress.v_mps, progress.tau_s)
    assert _lateness(fab_map, plan, unaware, life_s) < result.final_lateness_s - 5.0


def test_the_longer_it_has_stood_the_later_a_heavy_tailed_wait_is_forecast_to_end() -> None:
    """Log-normal blocking times (median 12 s, log sd 0.9): an obstacle that has stood 60 s
    is likely to stay long yet, one of 5 s to leave soon. The forecast's median end moves
    by what the median blocking time given each moves (computed here from plain draws kept
    beyond each), not by the 55 s between the two moments."""
    spec = _spec((50.0, 50.0), (90.0, 0.0, 55.0), 200.0)
    result = simulate(spec, PAPER, max_overrun_s=400.0)
    plan = plan_mission(spec)
    model = ObstacleModel.known(ZoneGrid.of_map(PAPER), 0.0, 12.0, 0.9)
    plain = 12.0 * np.exp(0.9 * np.random.default_rng(3).standard_normal(2_000_000))
    ends, medians = [], []
    for after_s in (5.0, 60.0):
        progress, now = _progress_at(result, after_s)
        assert now == "waiting"
        f = forecast(plan, PAPER, model, progress=progress, samples=4000, seed=1)
        assert f.lateness_p50_s > 0.0  # late in most draws: the median is not clipped at 0
        ends.append(f.lateness_p50_s)
        medians.append(float(np.median(plain[plain > after_s])))
    assert ends[1] - ends[0] == pytest.approx(medians[1] - medians[0], abs=1.5)
    assert ends[1] - ends[0] > 55.0 + 5.0
