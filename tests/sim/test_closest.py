"""The least gap between two chassis of a large fleet, found through a grid of candidate
pairs, against the sweep over every pair: the same gap (to GAP_TOL_M), the pair at it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.shared import GAP_TOL_M, closest_by_sweep, closest_robots, rect_distance
from sim.types import Rect


def _fleet(rng: np.random.Generator, n: int, spread_m: float, aligned: bool) -> dict[str, Rect]:
    out = {}
    for i in range(n):
        yaw = 0.0 if aligned else float(rng.uniform(-math.pi, math.pi))
        x, y = rng.uniform(-spread_m, spread_m, 2)
        if aligned:  # lanes 1.4 m apart, robots 1.2 m apart along them: many equal gaps
            x, y = round(x / 1.2) * 1.2, round(y / 1.4) * 1.4
        out[f"r{i}"] = Rect(float(x), float(y), 0.8, 0.55, yaw)
    return out


@pytest.mark.parametrize("seed", range(12))
def test_the_grid_finds_the_least_gap_the_sweep_finds(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(64, 400))
    spread = float(rng.choice([5.0, 20.0, 80.0, 300.0]))
    feet = _fleet(rng, n, spread, aligned=seed % 3 == 0)
    if seed % 4 == 1:  # duplicates: a robot over another (gap 0)
        feet["twin"] = feet["r0"]
    for below in (0.3, 2.0, 10.0, 1e3):
        gap, pair = closest_robots(feet, below)
        ref, ref_pair = closest_by_sweep(feet, below)
        assert gap == pytest.approx(ref, abs=GAP_TOL_M)
        assert (pair is None) == (ref_pair is None) or abs(ref - below) <= GAP_TOL_M
        if pair is not None:
            assert rect_distance(feet[pair[0]], feet[pair[1]]) == gap and pair[0] < pair[1]


def test_few_robots_are_swept_and_far_ones_have_no_pair() -> None:
    feet = {"a": Rect(0, 0, 0.8, 0.55), "b": Rect(3, 0, 0.8, 0.55), "c": Rect(0, 9, 0.8, 0.55)}
    assert closest_robots(feet, 10.0) == closest_by_sweep(feet, 10.0)
    assert closest_robots(feet, 10.0)[1] == ("a", "b")
    far = {f"r{i}": Rect(20.0 * i, 0.0, 0.8, 0.55) for i in range(100)}
    assert closest_robots(far, 10.0) == (10.0, None)
    far["r5"] = Rect(math.nan, 0.0, 0.8, 0.55)  # not finite: the sweep decides
    assert closest_robots(far, 10.0) == closest_by_sweep(far, 10.0)


def test_a_close_pair_is_found_whichever_cells_it_straddles() -> None:
    """One pair about 0.4 m apart in any direction, anywhere, among robots 30 m apart:
    across a cell's side or its corner, the grid finds it."""
    rng = np.random.default_rng(5)
    base = {f"f{i}": Rect(30.0 * (i % 10), 30.0 * (i // 10), 0.8, 0.55) for i in range(100)}
    for _ in range(300):
        x, y = 30.0 * rng.integers(0, 9, 2) + rng.uniform(5, 25, 2)  # between the others
        ang = float(rng.uniform(0, 2 * math.pi))
        d = 0.97 + 0.4  # centre to centre: the chassis about 0.4 m apart
        feet = dict(base)
        feet["a"] = Rect(float(x), float(y), 0.8, 0.55, float(rng.uniform(0, math.pi)))
        feet["b"] = Rect(float(x + d * math.cos(ang)), float(y + d * math.sin(ang)), 0.8, 0.55)
        for below in (0.45, 2.0):
            gap, pair = closest_robots(feet, below)
            ref, ref_pair = closest_by_sweep(feet, below)
            assert pair == ref_pair and gap == pytest.approx(ref, abs=GAP_TOL_M)
        assert pair == ("a", "b")
