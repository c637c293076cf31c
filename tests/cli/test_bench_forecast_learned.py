"""The learned forecast's bench: a history taught by full simulations, on a few missions."""

from __future__ import annotations

from cli.benchmarks.forecast import cases
from cli.benchmarks.forecast_learned import bench_forecast_learned, history_of
from service.fleet.zonehistory import sightings_of


def test_a_learning_mission_brings_its_route_and_its_obstacles_as_the_service_stores_them() -> None:
    case = next(c for c in cases(30, seed=101) if c.spec.disturbances)
    route = history_of(case)
    assert route.points[0] == (case.spec.start.x, case.spec.start.y)
    assert len(route.points) == len(case.spec.waypoints) + 1
    assert {e.kind for e in route.events} <= {
        "obstacle_detected", "obstacle_action", "obstacle_cleared"
    }  # fmt: skip
    met = sightings_of(route.events)
    assert 1 <= len(met) <= len(case.spec.disturbances)


def test_the_bench_reports_the_learned_forecast_beside_its_ceiling() -> None:
    both = bench_forecast_learned(learn=12, judged=5)
    assert both["continuous"]["shape"] > 0
    got = both["zoned"]
    assert got["learned_from"] == 12 and got["missions"] == 5
    for name in ("learned", "ceiling"):
        assert 0.0 <= got[name]["brier"] <= 1.0
        assert 0.0 <= got[name]["mean_p_late"] <= 1.0
    assert got["learned"]["late_share"] in {k / 5 for k in range(6)}
    assert "zones" in got["rates"]
