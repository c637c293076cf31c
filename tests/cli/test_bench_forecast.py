"""The forecast's calibration bench: its figures' shape, on a few missions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cli.benchmarks.forecast import bench_forecast, cases, reliability
from sim.fabmap import load_map
from sim.planning import check_on_map, plan_mission


def test_reliability_bins_hold_the_mean_forecast_and_the_observed_share() -> None:
    p = np.array([0.05, 0.07, 0.55, 0.95, 1.0])
    late = np.array([0.0, 1.0, 1.0, 1.0, 1.0])
    assert reliability(p, late) == [
        [0.0, 0.1, 0.06, 0.5, 2],
        [0.5, 0.6, 0.55, 1.0, 1],
        [0.9, 1.0, 0.975, 1.0, 2],
    ]


def test_the_cases_are_feasible_missions_on_the_paper_map_with_obstacles_of_places() -> None:
    fab_map = load_map("paper")
    drawn = cases(20)
    assert [c.index for c in drawn] == list(range(20))
    assert any(c.spec.disturbances for c in drawn)
    for c in drawn:
        assert not check_on_map(c.spec, fab_map)
        route = sum(leg.distance_m for leg in plan_mission(c.spec).legs)
        assert all(0 <= d.at_m <= route for d in c.spec.disturbances if d.at_m is not None)
    assert [c.spec for c in cases(20)] == [c.spec for c in drawn]  # seeded


def test_the_bench_reports_the_issues_figures_and_draws_the_diagram(tmp_path: Path) -> None:
    got = bench_forecast(missions=6, out=tmp_path, uniform_missions=4)
    for key in ("missions", "brier", "brier_climatology", "reliability"):
        assert key in got
    assert got["missions"] == 6
    assert got["ms_per_mission_1000_samples"] > 0
    assert sum(int(b[4]) for b in got["reliability"]) == 6
    assert 0.0 <= got["brier"] <= 1.0
    assert Path(got["figure"]).stat().st_size > 10_000
    assert got["brier_skill"] is None or got["brier_skill"] <= 1.0
    assert got["uniform_fab"]["missions"] == 4
    assert 0.0 <= got["p90_coverage"] <= 1.0
    assert 0.0 <= got["surrogate_agrees_on_late"] <= 1.0


def test_an_obstacle_of_a_place_must_be_ahead_of_the_robot() -> None:
    from sim.planning import PlanError
    from sim.types import Disturbance, MissionSpec, Pose, Waypoint

    spec = MissionSpec(
        Pose(0.0, 0.0, 0.0),
        (Waypoint(20.0, 0.0, 0.0, 30.0),),
        disturbances=(Disturbance(0.0, 0.8, 0.8, 5.0, x=10.0, y=0.0, at_m=5.0),),
    )
    with pytest.raises(PlanError, match="at_m must be >= 0 m, and goes with ahead_m"):
        plan_mission(spec)


def test_a_leg_is_never_planned_below_its_t_min_by_the_rounding() -> None:
    from cli.benchmarks.forecast import _planned_s

    assert _planned_s(11.0249, 1.0004) == 11.03  # round() alone gives 11.02: refused
    assert _planned_s(11.0249, 1.3) == round(11.0249 * 1.3, 2)  # the draws as they were
