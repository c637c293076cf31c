"""The forecast's surrogate against the full simulation, case by case, and the forecast's
answers: busy zones, late starts, progress, determinism."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sim import lookout
from sim.events import ObstacleDetected
from sim.fabmap import load_map
from sim.forecast import (
    BIN_M,
    Met,
    Progress,
    _leg_bins,
    forecast,
    lateness_with,
)
from sim.lasers import lateral_clearance, lateral_clearances
from sim.obstacle_model import ObstacleModel, Sighting
from sim.params import SimConfig
from sim.placement import half_extents
from sim.planning import MissionPlan, plan_mission
from sim.runner import simulate
from sim.scenarios import paper_mission
from sim.types import Disturbance, MissionSpec, Pose, Waypoint
from sim.zones import ZoneGrid

PAPER = load_map("paper")
OPEN = load_map("open")
CONFIG = SimConfig()


def _spec(
    start: tuple[float, float],
    legs: list[tuple[float, float, float]],
    at_m: list[tuple[float, float]],
) -> MissionSpec:
    return MissionSpec(
        Pose(*start, 0.0),
        tuple(Waypoint(x, y, 0.0, d) for x, y, d in legs),
        "asap",
        tuple(Disturbance(0.0, 0.8, 0.8, life, 3.0, at_m=m) for m, life in at_m),
    )


def _met(plan: MissionPlan, at_m: list[tuple[float, float]]) -> list[Met]:
    out = []
    for m, life in at_m:
        done = 0.0
        for j, lp in enumerate(plan.legs):
            if done <= m < done + lp.distance_m:
                out.append(Met(j, m - done, life))
                break
            done += lp.distance_m
    return out


CASES = {
    # a bypass in the open with 11.6 s of slack: late by what the slack cannot absorb
    "bypass, little slack": (OPEN, (0.0, 0.0), [(60.0, 0.0, 50.0)], [(20.0, 60.0)]),
    "bypass, enough slack": (OPEN, (0.0, 0.0), [(60.0, 0.0, 60.0)], [(20.0, 60.0)]),
    # the aisle of the paper's second leg: no room beside, the robot waits
    "wait in the aisle": (PAPER, (50.0, 50.0), [(90.0, 0.0, 55.0)], [(20.0, 20.0)]),
    "two waits at once": (PAPER, (50.0, 50.0), [(90.0, 0.0, 55.0)], [(20.0, 20.0), (21.0, 10.0)]),
    "gone before the robot stops": (PAPER, (50.0, 50.0), [(90.0, 0.0, 52.0)], [(20.0, 2.0)]),
    "near a waypoint: met on the next leg": (
        OPEN,
        (0.0, 0.0),
        [(60.0, 0.0, 50.0), (60.0, 40.0, 35.0)],
        [(58.5, 60.0)],
    ),
    # Obstacles that step in while a bypass is under way (the first one stops the robot
    # with 2.4 m to go; its pass point is 5.2 m past where the robot was when it stepped
    # in): seen whole beside the lane, the pass point moves past it...
    "one more passed in the same bypass": (
        OPEN, (0.0, 0.0), [(60.0, 0.0, 60.0)], [(20.0, 60.0), (24.0, 30.0)],
    ),
    # ...seen only in part: it stands in the way of the step back and holds the robot
    # aside until it has left (the surrogate let the bypass pass it: 26 s short)...
    "one in the way of the step back": (
        OPEN, (0.0, 0.0), [(60.0, 0.0, 60.0)], [(20.0, 60.0), (25.0, 30.0)],
    ),
    # ...unseen from the bypass: met as the robot is back on the path (15 s short)
    "one met after the bypass": (
        OPEN, (0.0, 0.0), [(60.0, 0.0, 60.0)], [(20.0, 60.0), (25.1, 30.0)],
    ),
    # a bypass whose pass point is the waypoint: it waits beside it while the obstacle
    # stands there (the surrogate went on at once: 27 s short)
    "bypass beside a taken waypoint": (OPEN, (0.0, 0.0), [(40.0, 0.0, 45.0)], [(36.0, 40.0)]),
}  # fmt: skip


@pytest.mark.parametrize("name", list(CASES))
def test_the_surrogate_ends_within_a_second_of_the_full_simulation(name: str) -> None:
    fab_map, start, legs, at_m = CASES[name]
    spec = _spec(start, legs, at_m)
    plan = plan_mission(spec)
    physics = simulate(spec, fab_map).final_lateness_s
    assert lateness_with(plan, fab_map, _met(plan, at_m)) == pytest.approx(physics, abs=1.0)


def test_the_first_case_is_late_so_that_the_comparison_means_something() -> None:
    fab_map, start, legs, at_m = CASES["bypass, little slack"]
    assert simulate(_spec(start, legs, at_m), fab_map).final_lateness_s > 5.0


@pytest.mark.parametrize(("scenario", "physics_s"), [(3, 8.91), (4, 18.93)])
def test_the_surrogate_ends_the_papers_scenarios_within_a_second(
    scenario: int, physics_s: float
) -> None:
    """Their obstacles step in at times: met where the plan puts the robot then."""
    spec = paper_mission(scenario)
    plan = plan_mission(spec)
    met = []
    for d in spec.disturbances:
        for j, lp in enumerate(plan.legs):
            if lp.planned_start_s <= d.at_s < lp.planned_end_s:
                assert d.lifetime_s is not None
                met.append(Met(j, lp.profile.at(d.at_s)[0], d.lifetime_s))
    assert lateness_with(plan, PAPER, met) == pytest.approx(physics_s, abs=1.0)


def test_the_batched_decision_is_the_navigators_on_every_metre_of_the_papers_route() -> None:
    plan = plan_mission(paper_mission(1))
    nav = CONFIG.nav
    seen = set()
    for lp in plan.legs:
        bins = _leg_bins(lp, PAPER, GRID, CONFIG, 0.0)
        ha, hc = half_extents(CONFIG.robot, lp.heading_rad, 0.0)
        for s, got in zip(bins.s_bin, bins.bypass_bin, strict=True):
            s_near = s + 3.0 + ha
            if s_near > lp.distance_m + ha + nav.protection_m:
                assert got == -1
                continue
            action, _ = lookout.choose_bypass(
                (np.empty(0), np.empty(0)), PAPER, lp, min(s + 2.4, lp.distance_m), s_near,
                -0.4, 0.4, ha, hc, nav,
            )  # fmt: skip
            assert got == (0 if action == "wait" else 1), (lp.index, s)
            seen.add(action)
    assert seen == {"wait", "bypass_left", "bypass_right"}  # aisle, open floor, a wall left


def test_batched_lateral_clearances_are_the_single_ones() -> None:
    rng = np.random.default_rng(3)
    lp = plan_mission(paper_mission(1)).legs[1]
    s_lo = rng.uniform(-5, lp.distance_m, 60)
    s_hi = s_lo + rng.uniform(0, 8, 60)
    for side in (1, -1):
        batch = lateral_clearances(
            PAPER, (lp.start.x, lp.start.y), lp.heading_rad, s_lo, s_hi, 0.0, side
        )
        one = [
            lateral_clearance(PAPER, (lp.start.x, lp.start.y), lp.heading_rad, a, b, 0.0, side)
            for a, b in zip(s_lo, s_hi, strict=True)
        ]
        assert batch == pytest.approx(one)


GRID = ZoneGrid.of_map(PAPER)


def _route_plan(y: float) -> MissionPlan:
    """40 m east at height y on the floor of the paper map, 50 s (24 s over its t_min at
    the max limits: one bypass fits)."""
    return plan_mission(MissionSpec(Pose(95.0, y, 0.0), (Waypoint(135.0, y, 0.0, 50.0),)))


def test_a_route_through_a_zone_of_many_long_blockings_is_more_likely_late() -> None:
    busy_y, quiet_y = 25.0, 45.0
    busy_zones = GRID.lengths([(95.0, busy_y), (135.0, busy_y)])
    travelled = {z: 2000.0 for z in busy_zones}
    sightings = [
        Sighting(x, busy_y, "wait", 90.0)
        for z in busy_zones
        for x in np.linspace(GRID.zone(z).x0 + 0.5, GRID.zone(z).x1 - 0.5, 200)
    ]
    model = ObstacleModel.learn(GRID, travelled, sightings)
    busy = forecast(_route_plan(busy_y), PAPER, model)
    quiet = forecast(_route_plan(quiet_y), PAPER, model)
    assert busy.p_late > 0.5 + quiet.p_late, (busy.p_late, quiet.p_late)
    assert busy.lateness_p50_s > quiet.lateness_p90_s


def test_a_later_start_is_likelier_late_and_a_robot_at_its_goal_is_not() -> None:
    model = ObstacleModel(GRID)
    plan = plan_mission(paper_mission(1))
    p = [forecast(plan, PAPER, model, start_delay_s=d).p_late for d in (0.0, 20.0, 40.0, 70.0)]
    assert all(a < b for a, b in itertools.pairwise(p))
    assert p[-1] == 1.0  # 70 s late at the start: beyond the 61 s margin
    last = plan.legs[-1]
    tau = last.planned_end_s - 2.0  # nearer the goal than an obstacle can step in (on plan)
    s_m, v_mps, _ = last.profile.at(tau)
    done = forecast(plan, PAPER, model, progress=Progress(len(plan.legs) - 1, s_m, v_mps, tau))
    assert done.p_late == 0.0


def test_a_start_delay_per_draw_is_carried_draw_by_draw() -> None:
    model = ObstacleModel(GRID)
    plan = plan_mission(paper_mission(1))
    delays = np.where(np.arange(1000) % 2 == 0, 0.0, 80.0)
    f = forecast(plan, PAPER, model, start_delay_s=delays)
    assert np.all(f.lateness_s[1::2] > 0)  # 80 s behind: late whatever happens
    assert 0.5 <= f.p_late < 1.0


def test_the_same_seed_gives_the_same_forecast() -> None:
    model = ObstacleModel(GRID)
    plan = plan_mission(paper_mission(1))
    a, b = forecast(plan, PAPER, model, seed=5), forecast(plan, PAPER, model, seed=5)
    assert a.public() == b.public()
    assert np.array_equal(a.end_s, b.end_s)
    assert set(a.public()) == {"p_late", "lateness_p50_s", "lateness_p90_s", "samples"}


def test_samples_must_be_at_least_one() -> None:
    with pytest.raises(ValueError, match="samples must be at least 1"):
        forecast(plan_mission(paper_mission(1)), PAPER, ObstacleModel(GRID), samples=0)


def test_an_obstacle_of_a_place_steps_in_when_the_robot_comes_there() -> None:
    spec = _spec((0.0, 0.0), [(60.0, 0.0, 60.0)], [(30.0, 5.0)])
    run = simulate(spec, OPEN)
    seen = [e for e in run.events if isinstance(e, ObstacleDetected)]
    assert len(seen) == 1
    assert seen[0].x == pytest.approx(30.0, abs=0.2)  # seen at the next scan
    assert math.isclose(seen[0].y, 0.0, abs_tol=0.1)


def test_bins_are_a_metre_long() -> None:
    lp = plan_mission(paper_mission(1)).legs[0]
    bins = _leg_bins(lp, PAPER, GRID, CONFIG, 0.0)
    assert bins.ds_bin.sum() == pytest.approx(lp.distance_m)
    assert bins.ds_bin.max() == pytest.approx(BIN_M)
