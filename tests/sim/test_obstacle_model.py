"""The obstacle model: the paper's prior, each zone moving toward its own history, and the
hierarchical estimates against a known distribution of zones."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sim.fabmap import load_map
from sim.obstacle_model import (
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


def test_enough_is_shown_from_the_weights_and_switches_nothing() -> None:
    """`enough` says the zone's own history has ENOUGH_WEIGHT of its model in both rate and
    blocking time; the rate is the same blend either side of it (no switch)."""
    others = [f"z{c}-5" for c in range(2, 14)]  # zones of differing rates around it
    rates: list[float] = []
    enough: list[bool] = []
    for metres in np.linspace(20.0, 2000.0, 100):
        travelled = {ZONE: float(metres)} | dict.fromkeys(others, 500.0)
        seen = [Sighting(CX, CY, "wait", 20.0) for _ in range(int(metres / 10))]
        for k, zone in enumerate(others):
            x, y = GRID.zone(zone).centre
            seen += [Sighting(x, y, "wait", 5.0 + 10 * k) for _ in range(2 + 8 * (k % 4))]
        z = ObstacleModel.learn(GRID, travelled, seen).of(ZONE)
        beta, m = z.prior.metres, z.prior_rate_per_m or z.prior.rate_per_m
        assert z.rate_per_m == pytest.approx((beta * m + z.obstacles) / (beta + z.metres))
        rates.append(z.rate_per_m)
        enough.append(z.enough)
    assert not enough[0] and enough[-1]
    flip = enough.index(True)
    assert rates[flip - 1] == pytest.approx(rates[flip], rel=0.02)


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


# ------------------------------------------------------------------ a known distribution

SHAPE, MEAN_RATE = 0.7, 0.03  # zone rates [1/m]: Gamma, shape 0.7, mean one per 33 m


def _fab(seed: int) -> tuple[dict[str, float], dict[str, float]]:
    """Each zone's true rate [1/m] (Gamma) and its blocking-time scale [s] (log-normal
    about 15 s: zones differ), for a fab drawn with `seed`."""
    rng = np.random.default_rng(seed)
    zones = [z.id for z in GRID.zones()]
    rates = rng.gamma(SHAPE, MEAN_RATE / SHAPE, len(zones))
    scales = 15.0 * np.exp(0.6 * rng.standard_normal(len(zones)))
    return dict(zip(zones, rates, strict=True)), dict(zip(zones, scales, strict=True))


def _observe(
    rates: dict[str, float],
    scales: dict[str, float],
    metres: dict[str, float],
    rng: np.random.Generator,
) -> ObstacleModel:
    """The model after Poisson counts at the true rates over the exposures `metres`, one in
    three of the obstacles a wait whose blocking time is seen (Gamma of shape 2: not
    log-normal)."""
    sightings: list[Sighting] = []
    for zone, m in metres.items():
        cx, cy = GRID.zone(zone).centre
        for _ in range(int(rng.poisson(rates[zone] * m))):
            wait = rng.random() < 1 / 3
            blocked = float(rng.gamma(2.0, scales[zone] / 2.0)) if wait else None
            sightings.append(Sighting(cx, cy, "wait" if wait else "bypass_left", blocked))
    return ObstacleModel.learn(GRID, metres, sightings)


def test_the_estimates_converge_to_a_known_distribution_as_history_grows() -> None:
    rates, scales = _fab(3)
    rng = np.random.default_rng(4)
    travel = {z: float(rng.lognormal(0.0, 1.0)) for z in rates}  # how busy each zone's traffic is
    errors = []
    for per_zone_m in (100.0, 1000.0, 10000.0):
        metres = {z: per_zone_m * t for z, t in travel.items()}
        model = _observe(rates, scales, metres, rng)
        est = np.array([model.of(z).rate_per_m for z in rates])
        true = np.array(list(rates.values()))
        errors.append(float(np.median(np.abs(np.log(est / true)))))
    assert errors[0] > errors[1] > errors[2]
    expected = {z: rates[z] * metres[z] for z in rates}
    enough = [z for z in rates if expected[z] >= 150]  # enough travel: 150 obstacles expected
    assert len(enough) >= 40
    ratio = np.array([model.of(z).rate_per_m / rates[z] for z in enough])
    assert np.mean(np.abs(ratio - 1) < 0.2) >= 0.95
    assert np.median(ratio) == pytest.approx(1.0, abs=0.05)  # no bias
    # the population level: the prior's strength (β = shape / mean) and mean from the spread
    assert model.prior.metres == pytest.approx(SHAPE / MEAN_RATE, rel=0.35)
    assert model.prior.rate_per_m == pytest.approx(np.mean(list(rates.values())), rel=0.25)
    # blocking times differ by zone, and a zone with many waits follows its own
    many = [z for z in enough if len(model.of(z).blockings) >= 60]
    assert len(many) >= 10
    assert model.prior.weight < 20  # the zones' levels differ: little pooling of blocking
    median_true = {z: scales[z] / 2.0 * 1.678 for z in many}  # Gamma(2) median: 1.678 scale
    got = np.array([model.of(z).blocking_quantiles((0.5,))[0] / median_true[z] for z in many])
    assert np.mean(np.abs(got - 1) < 0.2) >= 0.8


def _neg_log_poisson(rate: np.ndarray, n: np.ndarray, metres: np.ndarray) -> float:
    lam = np.maximum(rate * metres, 1e-12)
    return float(np.mean(lam - n * np.log(lam)))


def test_the_blend_beats_the_prior_alone_and_the_raw_zone_rate_on_held_out_travel() -> None:
    """Learn from a little travel per zone, score the rates on new travel in the same zones
    (mean Poisson log score, lower is better): the hierarchical blend beats the fitted
    population mean alone and each zone's raw count over its metres, fab after fab."""
    wins = 0
    for seed in range(8):
        rates, scales = _fab(100 + seed)
        rng = np.random.default_rng(200 + seed)
        metres = {z: float(rng.uniform(20.0, 150.0)) for z in rates}
        model = _observe(rates, scales, metres, rng)
        zones = list(rates)
        later = np.full(len(zones), 500.0)
        n_later = rng.poisson(np.array([rates[z] for z in zones]) * later)
        blend = np.array([model.of(z).rate_per_m for z in zones])
        pooled = np.full(len(zones), model.prior.rate_per_m)
        raw = np.array([model.of(z).obstacles / metres[z] for z in zones])
        scores = [_neg_log_poisson(r, n_later, later) for r in (blend, pooled, raw)]
        wins += scores[0] < min(scores[1:])
    assert wins == 8


def test_neighbours_lend_strength_where_the_fab_is_smooth() -> None:
    """Rates that change slowly across the floor (busy on the left, quiet on the right):
    the fit leans on the neighbours (τ well below the travel of a zone's neighbours), and a
    zone with no history takes its neighbours' rate rather than the fab's mean."""
    zones = list(GRID.zones())
    rates = {z.id: 0.2 * math.exp(-z.col / 3.0) + 0.001 for z in zones}
    rng = np.random.default_rng(9)
    metres = {z.id: 400.0 for z in zones if z.id != "z0-3"}
    model = _observe(rates, dict.fromkeys(rates, 10.0), metres, rng)
    assert model.prior.neighbour_m < 1000.0
    unseen = model.of("z0-3")
    assert unseen.metres == 0
    assert unseen.rate_per_m == pytest.approx(rates["z0-3"], rel=0.35)
    assert abs(unseen.rate_per_m - rates["z0-3"]) < abs(model.prior.rate_per_m - rates["z0-3"])
