"""Blocking times from waits (seen whole) and bypasses (only known longer): the
Kaplan-Meier law recovers a known distribution where the waits alone are far too short."""

from __future__ import annotations

import numpy as np
import pytest

from sim.blocking import BlockingLaw


def _history(seed: int, n: int = 4000) -> tuple[np.ndarray, list[float], list[float]]:
    """True blocking times (Gamma of shape 2, mean 16 s: not log-normal) of obstacles met
    where there is room to pass (four in five) or not. Where there is room, one is seen
    whole only if it leaves before the robot is at rest (2 to 5 s), else it is bypassed
    and only known to be longer than that; where there is none, it is waited for."""
    rng = np.random.default_rng(seed)
    true = rng.gamma(2.0, 8.0, n)
    at_rest = rng.uniform(2.0, 5.0, n)
    room = rng.random(n) < 0.8
    exact = [float(t) for t, r, c in zip(true, room, at_rest, strict=True) if not r or t < c]
    longer = [float(c) for t, r, c in zip(true, room, at_rest, strict=True) if r and t >= c]
    return true, exact, longer


def _no_tail(rng: np.random.Generator, n: int) -> np.ndarray:
    raise AssertionError("the law had no tail to draw")


def test_the_law_recovers_the_true_quantiles_where_the_waits_alone_are_too_short() -> None:
    true, exact, longer = _history(1)
    law = BlockingLaw.of(exact, longer)
    draws = law.draw(np.random.default_rng(2), 40_000, _no_tail)
    for q in (0.25, 0.5, 0.9):
        assert np.quantile(draws, q) == pytest.approx(np.quantile(true, q), rel=0.1)
    assert np.median(exact) < 0.8 * np.median(true)  # the times seen whole alone: too short


def test_what_is_only_known_longer_past_the_last_time_seen_whole_is_drawn_above_it() -> None:
    law = BlockingLaw.of([2.0, 4.0], [1.0, 5.0, 9.0])
    # 2 s: 1 of 4 at risk; 4 s: 1 of 3 at risk; the rest, 1/2, beyond 5 s and 9 s
    assert law.times_s.tolist() == [2.0, 4.0]
    assert law.probs.tolist() == pytest.approx([0.25, 0.25])
    assert law.tail_mass == pytest.approx(0.5)
    assert law.tail_from_s.tolist() == [5.0, 9.0]
    rng = np.random.default_rng(3)
    draws = law.draw(rng, 20_000, lambda r, n: r.exponential(10.0, n))
    tail = draws[draws > 4.0]
    assert len(tail) / len(draws) == pytest.approx(0.5, abs=0.02)
    assert tail.min() > 5.0
    assert np.mean(tail > 9.0) == pytest.approx(0.5 + 0.5 * np.exp(-0.4), abs=0.03)


def test_a_law_of_nothing_is_the_fallback_and_a_fallback_without_room_keeps_the_bound() -> None:
    rng = np.random.default_rng(4)
    empty = BlockingLaw.of([], [])
    assert np.all(empty.draw(rng, 50, lambda r, n: np.full(n, 7.0)) == 7.0)
    beyond = BlockingLaw.of([], [30.0])
    assert np.all(beyond.draw(rng, 50, lambda r, n: np.full(n, 7.0)) == 30.0)
