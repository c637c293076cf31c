"""The traffic decision's fleet index (sim/traffic_index.py) against plain scans."""

from __future__ import annotations

import math

import numpy as np

from sim.traffic_index import FleetIndex, touching


def _to_segment(x: float, y: float, e: np.ndarray) -> float:
    d = e[2:] - e[:2]
    rel = np.array([x, y]) - e[:2]
    t = float(np.clip(rel @ d / max(float(d @ d), 1e-12), 0.0, 1.0))
    return float(np.hypot(*(rel - t * d)))


def test_the_index_answers_as_a_scan_of_every_robot() -> None:
    rng = np.random.default_rng(11)
    for _ in range(30):
        n = int(rng.integers(1, 25))
        ids = [f"r{i}" for i in rng.permutation(n)]
        xy = [tuple(p) for p in rng.uniform(0, 30, (n, 2)).tolist()]
        cells_of = {
            rid: [np.unique(rng.integers(0, 60, int(rng.integers(0, 8)))) for _ in range(2)]
            for rid in ids
        }
        legs_of = {
            rid: [tuple(rng.uniform(0, 30, 4).tolist()) for _ in range(int(rng.integers(0, 3)))]
            for rid in ids
        }
        index = FleetIndex.build(ids, xy, cells_of, legs_of)
        for _ in range(20):
            me = ids[int(rng.integers(n))] if rng.random() < 0.9 else "nobody"
            keys = np.unique(rng.integers(0, 60, int(rng.integers(0, 6))))
            taken = any(
                np.isin(keys, k).any() for rid, ks in cells_of.items() if rid != me for k in ks
            )
            assert index.taken_by_others(keys, me) == taken
            x, y = rng.uniform(0, 30, 2).tolist()
            reach = float(rng.uniform(0, 10))
            got = index.legs_near(x, y, reach, me)
            within = [
                e for rid, es in legs_of.items() if rid != me for e in es
                if _to_segment(x, y, np.array(e)) < reach
            ]  # fmt: skip
            rows = {tuple(r) for r in got.tolist()}
            assert all(tuple(e) in rows for e in within)  # none that comes near is left out
            assert all(tuple(r) in {e for rid, es in legs_of.items() if rid != me for e in es}
                       for r in got.tolist())  # fmt: skip
            near = [
                rid for rid, (bx, by) in zip(ids, xy, strict=True)
                if rid != me and math.hypot(bx - x, by - y) < reach
            ]  # fmt: skip
            assert index.robots_near(x, y, reach, me) == near


def test_touching_pairs_each_route_with_the_robots_whose_cells_meet_it() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        n = int(rng.integers(1, 9))
        routes = [np.unique(rng.integers(0, 40, int(rng.integers(0, 12)))) for _ in range(n)]
        marks = [np.unique(rng.integers(0, 40, int(rng.integers(0, 6)))) for _ in range(n)]
        got = touching(routes, marks)
        for i in range(n):
            meet = [j for j in range(n) if j != i and np.intersect1d(routes[i], marks[j]).size]
            assert got[i].tolist() == meet
    assert touching([], []) == []
