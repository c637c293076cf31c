"""The obstacle model: the paper's prior, and each zone moving toward its own history."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sim.fabmap import load_map
from sim.obstacle_model import (
    ENOUGH_WEIGHT,
    PAPER_PRIOR,
    ObstacleModel,
    Prior,
    Sighting,
    blocking_of_wait,
)
from sim.scenarios import PAPER_WAIT_S
from sim.zones import ZoneGrid

GRID = ZoneGrid.of_map(load_map("paper"))
ZONE = "z3-2"  # x 20-30 m, y 8-18 m
CX, CY = 25.0, 13.0


def test_the_prior_is_the_papers_obstacles_per_metre_and_its_waits() -> None:
    # 0 + 3 + 3 + 2 obstacles on four runs of the 194.75 m route
    assert PAPER_PRIOR.rate_per_m == pytest.approx(8 / (4 * 194.75), rel=1e-3)
    waits = sorted(PAPER_WAIT_S.values())
    assert PAPER_PRIOR.blocking_median_s == pytest.approx(math.prod(waits) ** (1 / 3))
    assert PAPER_PRIOR.weight == 3


def test_a_zone_without_history_is_the_prior() -> None:
    z = ObstacleModel(GRID).of(ZONE)
    assert (z.metres, z.obstacles, z.blockings) == (0.0, 0, ())
    assert z.rate_per_m == PAPER_PRIOR.rate_per_m
    assert (z.rate_weight, z.blocking_weight, z.enough) == (0.0, 0.0, False)
    p50, _ = z.blocking_quantiles()
    assert p50 == pytest.approx(PAPER_PRIOR.blocking_median_s, rel=0.05)


def _history(metres: float, every_m: float, blocking_s: float) -> ObstacleModel:
    n = int(metres / every_m)
    return ObstacleModel.learn(
        GRID, {ZONE: metres}, [Sighting(CX, CY, "wait", blocking_s) for _ in range(n)]
    )


def test_a_zone_moves_toward_what_it_saw_as_its_history_grows() -> None:
    seen_rate, seen_blocking = 1 / 10, 60.0  # an obstacle every 10 m, a minute each
    rates, p50s, weights = [], [], []
    for metres in (0.0, 50.0, 200.0, 1000.0, 5000.0):
        z = _history(metres, 10.0, seen_blocking).of(ZONE)
        rates.append(z.rate_per_m)
        p50s.append(z.blocking_quantiles()[0])
        weights.append(z.rate_weight)
    assert all(a < b for a, b in itertools.pairwise(rates))
    assert all(a <= b for a, b in itertools.pairwise(p50s))
    assert all(a < b for a, b in itertools.pairwise(weights))
    assert rates[-1] == pytest.approx(seen_rate, rel=0.05)  # 4 % prior left at 5 km
    assert p50s[-1] == pytest.approx(seen_blocking)
    assert abs(rates[1] - seen_rate) > abs(rates[-1] - seen_rate)


def test_enough_history_is_four_times_the_priors_weight_in_metres_and_waits() -> None:
    need_m = PAPER_PRIOR.metres * ENOUGH_WEIGHT / (1 - ENOUGH_WEIGHT)  # 800 m
    need_waits = PAPER_PRIOR.weight * ENOUGH_WEIGHT / (1 - ENOUGH_WEIGHT)  # 12
    assert (need_m, need_waits) == pytest.approx((800.0, 12.0))
    assert _history(need_m, need_m / 12, 20.0).of(ZONE).enough
    assert not _history(need_m, need_m / 11, 20.0).of(ZONE).enough  # 11 waits
    assert not _history(need_m - 10, (need_m - 10) / 12, 20.0).of(ZONE).enough


def test_a_bypassed_obstacle_counts_for_the_rate_not_for_the_blocking_time() -> None:
    model = ObstacleModel.learn(GRID, {ZONE: 50.0}, [Sighting(CX, CY, "bypass_left")])
    z = model.of(ZONE)
    assert (z.obstacles, z.blockings) == (1, ())
    assert z.rate_per_m > PAPER_PRIOR.rate_per_m
    assert [m.zone.id for m in model.with_history()] == [ZONE]


def test_a_waits_blocking_time_leaves_out_the_time_the_way_must_be_seen_clear() -> None:
    assert blocking_of_wait(10.0, 32.5, stopped=True) == pytest.approx(22.0)
    assert blocking_of_wait(10.0, 12.0, stopped=False) == pytest.approx(2.0)


def test_a_known_model_draws_exactly_its_distribution() -> None:
    model = ObstacleModel.known(GRID, {ZONE: 0.2}, 12.0, 0.5)
    rng = np.random.default_rng(0)
    assert np.all(model.of(ZONE).draw_rates(rng, 5) == 0.2)
    assert np.all(model.of("z0-0").draw_rates(rng, 5) == 0.0)
    p50, p90 = model.of(ZONE).blocking_quantiles()
    assert p50 == pytest.approx(12.0, rel=0.05)
    assert p90 == pytest.approx(12.0 * math.exp(0.5 * 1.2816), rel=0.05)


def test_a_prior_refuses_what_is_not_a_distribution() -> None:
    with pytest.raises(ValueError, match="rate_per_m must be a finite number"):
        Prior(-1.0, 100.0, 10.0, 0.5, 3.0)
    with pytest.raises(ValueError, match="blocking_median_s must be positive"):
        Prior(0.01, 100.0, 0.0, 0.5, 3.0)
