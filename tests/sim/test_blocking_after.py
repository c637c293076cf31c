"""The blocking time of an obstacle that has stood a while already: the law given that it
is longer, for the log-normal, the Kaplan-Meier law with its tail and a zone's mixture of
its own law and the fab's; each against the unconditional draws kept where they are
longer (the definition of the conditional law)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.blocking import BlockingLaw, lognormal_above, lognormal_survival
from sim.fabmap import load_map
from sim.obstacle_model import PAPER_PRIOR, ObstacleModel, Sighting
from sim.zones import ZoneGrid

GRID = ZoneGrid.of_map(load_map("paper"))


def _kept_above(draws: np.ndarray, t_s: float) -> np.ndarray:
    kept = draws[draws > t_s]
    assert len(kept) > 2000, "too few unconditional draws beyond the bound to judge by"
    return kept


def _same_law(got: np.ndarray, want: np.ndarray, tol: float = 0.015) -> None:
    """The two samples' distribution functions within `tol` of each other everywhere
    (Kolmogorov's distance, at 39 of `want`'s quantiles: the laws may be discrete, where
    a quantile jumps from one time seen to the next)."""
    xs = np.quantile(want, np.linspace(0.025, 0.975, 39))
    gap = np.abs(np.mean(got[:, None] <= xs, axis=0) - np.mean(want[:, None] <= xs, axis=0))
    assert gap.max() < tol, f"the laws differ by {gap.max():.4f} at {xs[gap.argmax()]:.2f} s"


def test_the_lognormal_beyond_a_bound_is_the_lognormal_kept_beyond_it() -> None:
    rng = np.random.default_rng(1)
    plain = 12.0 * np.exp(0.9 * rng.standard_normal(400_000))
    for bound in (0.0, 5.0, 30.0, 60.0):
        got = lognormal_above(rng, np.full(20_000, bound), 12.0, 0.9)
        assert got.min() >= bound
        _same_law(got, _kept_above(plain, bound))
        share = float(np.mean(plain > bound))
        assert float(lognormal_survival(np.array([bound]), 12.0, 0.9)[0]) == pytest.approx(
            share, abs=0.003
        )


def test_a_bound_deep_in_the_tail_is_drawn_beyond_it_in_a_few_rounds() -> None:
    """At 20 log standard deviations: P = 1e-89, rejection from the plain law never ends."""
    bound = 12.0 * math.exp(0.9 * 20)
    got = lognormal_above(np.random.default_rng(2), np.full(1000, bound), 12.0, 0.9)
    assert (got > bound).all()
    assert np.median(got) < bound * math.exp(0.9 * 0.2)  # just past it: the tail is thin


def _history(seed: int) -> tuple[list[float], list[float]]:
    rng = np.random.default_rng(seed)
    true = rng.gamma(2.0, 8.0, 600)
    at_rest = rng.uniform(2.0, 5.0, 600)
    room = rng.random(600) < 0.6
    exact = [float(t) for t, r, c in zip(true, room, at_rest, strict=True) if not r or t < c]
    longer = [float(c) for t, r, c in zip(true, room, at_rest, strict=True) if r and t >= c]
    return exact, longer


def test_the_kaplan_meier_law_beyond_a_bound_is_its_draws_kept_beyond_it() -> None:
    exact, longer = _history(3)
    law = BlockingLaw.of(exact, longer)
    prior = PAPER_PRIOR
    rng = np.random.default_rng(4)
    plain = law.draw(rng, 400_000, prior.draw_lognormal)
    for bound in (3.0, 20.0, 45.0):
        got = law.draw_above(rng, 20_000, bound, prior.lognormal_survival, prior.lognormal_above)
        assert got.min() > bound
        _same_law(got, _kept_above(plain, bound))
        assert law.survival(bound, prior.lognormal_survival) == pytest.approx(
            float(np.mean(plain > bound)), abs=0.004
        )


def test_a_zones_blocking_time_after_a_wait_is_its_law_given_that_long() -> None:
    """A zone with a history of its own on a fab with one: the three layers (the zone's
    law, the fab's law, the anchor's log-normal) conditioned together."""
    exact, longer = _history(5)
    zone = GRID.zone_at(70.0, 30.0)
    x, y = 70.0, 30.0
    sightings = [Sighting(x, y, "wait", blocked_s=b) for b in exact[:40]]
    sightings += [Sighting(x, y, "bypass_left", longer_s=b) for b in longer[:60]]
    other = [Sighting(20.0, 10.0, "wait", blocked_s=b * 2.5) for b in exact[40:120]]
    model = ObstacleModel.learn(
        GRID, {zone: 800.0, GRID.zone_at(20.0, 10.0): 900.0}, [*sightings, *other]
    )
    zm = model.of(zone)
    assert 0.2 < zm.blocking_weight < 1.0  # a mixture: both parts matter
    rng = np.random.default_rng(6)
    plain = zm.draw_blocking(rng, 400_000)
    for elapsed in (0.0, 10.0, 30.0):
        got = zm.draw_blocking_after(rng, 20_000, elapsed)
        assert got.min() >= elapsed
        _same_law(got, _kept_above(plain, elapsed))


def test_a_known_lognormal_after_a_wait_is_that_lognormal_given_that_long() -> None:
    model = ObstacleModel.known(GRID, 0.01, 12.0, 0.9)
    got = model.of("z3-2").draw_blocking_after(np.random.default_rng(7), 20_000, 20.0)
    plain = 12.0 * np.exp(0.9 * np.random.default_rng(8).standard_normal(400_000))
    _same_law(got, _kept_above(plain, 20.0))
