"""The forecast bench through the live service: its missions and bodies, the ceiling, the
comparison with GET /history/forecast, and a small run through a real `ontime serve`."""

from __future__ import annotations

import copy
import math
import random

import numpy as np

from cli.benchmarks.forecast import random_mission, reliability, with_obstacles, zone_rates
from cli.benchmarks.forecast_served import (
    ceiling,
    disagreements,
    figures,
    first_places,
    mission_body,
    served_run,
    verdict,
)
from service.schemas.missioncreate import MissionCreate
from sim.fabmap import load_map
from sim.planning import check_on_map, plan_mission
from sim.types import Pose
from sim.zones import ZoneGrid


def test_a_mission_is_drawn_from_where_its_robot_stands_and_posted_with_its_obstacles() -> None:
    fab_map = load_map("paper")
    grid = ZoneGrid.of_map(fab_map)
    busy = {z.id: 0.2 for z in grid.zones()}  # [1/m]: about one obstacle every 5 m
    draws = np.random.default_rng(3)
    rng = random.Random(3)
    for start in first_places(fab_map, 5, random.Random(1)):
        spec = with_obstacles(random_mission(fab_map, rng, start), grid, busy, draws)
        assert spec.start == start
        assert not check_on_map(spec, fab_map)
        route_m = sum(leg.distance_m for leg in plan_mission(spec).legs)
        assert 5.0 <= route_m <= 120.0
        body = mission_body("f1", spec)
        assert "start" not in body and body["robot_id"] == "f1"
        posted = MissionCreate.model_validate(body)  # what the API's edge accepts
        assert len(posted.disturbances) == len(spec.disturbances)
        for d in posted.disturbances:
            assert d.ahead_m is not None and d.at_m is not None and 0 <= d.at_m <= route_m
            assert d.lifetime_s is not None and d.lifetime_s > 0
    # the obstacles are a Poisson process along the routes: about 0.2 a metre
    specs = [
        with_obstacles(random_mission(fab_map, rng, Pose(0.0, 0.0, 0.0)), grid, busy, draws)
        for _ in range(40)
    ]
    metres = sum(sum(leg.distance_m for leg in plan_mission(s).legs) for s in specs)
    count = sum(len(s.disturbances) for s in specs)
    assert abs(count - 0.2 * metres) < 4 * math.sqrt(0.2 * metres)


def test_the_first_places_are_free_and_apart() -> None:
    places = first_places(load_map("paper"), 6, random.Random(29))
    assert len(places) == 6
    for i, a in enumerate(places):
        for b in places[i + 1 :]:
            assert math.hypot(a.x - b.x, a.y - b.y) >= 4.0


def test_a_forecast_on_a_bins_edge_is_in_the_bin_it_opens_as_the_service_bins_it() -> None:
    rows = reliability(np.array([0.3, 0.6, 0.7, 0.29]), np.array([1.0, 0.0, 1.0, 0.0]))
    assert [(r[0], r[4]) for r in rows] == [(0.2, 1), (0.3, 1), (0.6, 1), (0.7, 1)]


def test_the_ceiling_knows_a_quiet_fab_from_a_busy_one() -> None:
    fab_map = load_map("paper")
    grid = ZoneGrid.of_map(fab_map)
    rng = random.Random(5)
    specs = [random_mission(fab_map, rng) for _ in range(8)]
    quiet = ceiling(specs, fab_map, {z.id: 0.0 for z in grid.zones()})
    busy = ceiling(specs, fab_map, {z.id: 0.5 for z in grid.zones()})
    assert quiet.tolist() == [0.0] * 8  # feasible, and nothing in the way
    assert np.all(busy >= quiet) and busy.mean() > 0.5
    assert (
        ceiling(specs, fab_map, zone_rates(grid)).tolist()
        == ceiling(specs, fab_map, zone_rates(grid)).tolist()
    )  # seeded


def _served_of(own: dict) -> dict:
    """GET /history/forecast's `at_submit` as the service would show `own`."""
    rows = {round(float(r[0]), 2): r for r in own["reliability"]}
    bins = []
    for k in range(10):
        r = rows.get(round(k / 10, 2))
        bins.append({"p_low": k / 10, "p_high": (k + 1) / 10, "n": 0 if r is None else r[4],
                     "mean_p_late": None if r is None else r[2],
                     "late_share": None if r is None else r[3]})  # fmt: skip
    keys = ("late_share", "mean_p_late", "brier", "brier_climatology", "brier_skill")
    return {"n": own["missions"], **{k: own[k] for k in keys},
            "p90_coverage": own["p90_coverage"], "bins": bins}  # fmt: skip


def test_the_comparison_names_every_figure_that_differs() -> None:
    p = np.array([0.05, 0.3, 0.35, 0.8, 0.9, 0.1])
    p90 = np.array([0.0, 2.0, 5.0, 20.0, 30.0, 0.0])
    lateness = np.array([0.0, 3.0, 1.0, 25.0, 10.0, 0.05])
    own = figures(p, p90, lateness)
    assert own["late_share"] == 0.6667 and own["p90_coverage"] == round(4 / 6, 4)
    served = _served_of(own)
    assert disagreements(own, served) == []
    off = copy.deepcopy(served)
    off["brier"] += 0.001
    off["bins"][3]["n"] += 1
    got = disagreements(own, off)
    assert len(got) == 2 and got[0].startswith("brier:") and got[1].startswith("bin 0.3")


def test_the_verdict_holds_each_figure_to_its_target() -> None:
    learned = {"brier_skill": 0.4, "mean_p_late": 0.42, "late_share": 0.4, "p90_coverage": 0.9,
               "reliability": [[0.0, 0.1, 0.05, 0.2, 30], [0.5, 0.6, 0.55, 0.9, 29]]}  # fmt: skip
    got = verdict(learned, 0.45)
    assert got["skill_share_of_ceiling"] == round(0.4 / 0.45, 3) and got["skill_met"]
    assert got["mean_met"] and got["p90_met"]
    assert got["worst_judged_bin_gap"] == 0.15 and not got["bins_met"]  # n 29 is not judged
    assert not verdict(learned, 0.6)["skill_met"]
    assert not verdict({**learned, "p90_coverage": 0.97}, 0.45)["p90_met"]


def test_a_small_run_through_the_service_matches_its_own_history() -> None:
    """Two robots learn from 4 missions and are judged on 6; the service's GET
    /history/forecast over the judged window says what the bench computed."""
    grid = ZoneGrid.of_map(load_map("paper"))
    got = served_run(zone_rates(grid), learn=4, judged=6, robots=2, speed=10.0)
    assert got["learning_completed"] + got["judged"] + sum(got["not_completed"].values()) >= 10
    assert got["judged"] == got["learned"]["missions"] >= 4
    assert got["history_forecast_disagrees"] == []
    assert 0.0 <= got["ceiling"]["brier"] <= 1.0
    assert sum(int(r[4]) for r in got["learned"]["reliability"]) == got["judged"]
    alone = got["alone_offline"]
    assert 0.0 <= alone["agrees_on_late"] <= 1.0
    assert 0.0 <= alone["learned"]["late_share"] == alone["ceiling"]["late_share"] <= 1.0
    assert sum(got["causes"]["lateness_s_by_cause"].values()) >= 0.0
    assert set(got["targets"]) >= {"skill_met", "mean_met", "bins_met", "p90_met"}
