"""A route's cells from its legs' grids kept (sim/traffic_routes.py) are those found anew."""

from __future__ import annotations

import numpy as np

from sim import cells
from sim.fabmap import load_map
from sim.traffic import Agent, RouteLeg, Traffic, TrafficParams


def test_route_cells_from_kept_grids_equal_those_found_anew() -> None:
    rng = np.random.default_rng(8)
    for step in (0.25, 0.1, 0.3):  # on the grid exactly, and steps whose sums round
        traffic = Traffic(load_map("open"), params=TrafficParams(step_m=step))
        for _ in range(40):
            pts = rng.uniform(-30, 30, (int(rng.integers(2, 5)), 2))
            legs = tuple(RouteLeg(k + 1, *pts[k], *pts[k + 1]) for k in range(len(pts) - 1))
            along = float(rng.uniform(0, legs[0].length_m))
            for s_m in (0.0, along, round(along / step) * step, legs[0].length_m):
                f = s_m / legs[0].length_m
                agent = Agent("a", pts[0][0] + f * (pts[1][0] - pts[0][0]),
                              pts[0][1] + f * (pts[1][1] - pts[0][1]), legs, s_m)  # fmt: skip
                s = traffic._sample(agent)
                keys, point = traffic._route_cells(s)
                want_keys, want_point = cells.disc_cells(
                    s.xy, traffic.disc_m, traffic.params.cell_m
                )
                assert np.array_equal(keys, want_keys) and np.array_equal(point, want_point)
            traffic._grids.forget_unused()


def test_narrow_stretches_from_the_fixtures_near_a_leg_equal_those_from_all() -> None:
    """The narrow-aisle table of a leg from the fixtures culled near it, against the whole
    map: random legs across the paper map and the aisle both ways."""
    paper = load_map("paper")
    culled, every = Traffic(paper), Traffic(paper, cull=False)
    rng = np.random.default_rng(2)
    xy = rng.uniform((-10, -12), (160, 62), (120, 2, 2))
    legs = [RouteLeg(1, *p, *q) for p, q in xy.tolist()]
    legs += [RouteLeg(1, 50, 50, 90, 0), RouteLeg(2, 90, 0, 50, 50)]
    narrow = 0
    for leg in legs:
        s = np.arange(0.0, leg.length_m, 0.25)
        got = culled.narrows.at(leg, s, culled.cull)
        assert np.array_equal(got, every.narrows.at(leg, s, every.cull))
        narrow += int(got.sum())
    assert narrow > 100  # some legs pass between fixtures


def test_first_and_last_samples_touching_cells_are_those_of_every_sample_touching() -> None:
    rng = np.random.default_rng(4)
    traffic = Traffic(load_map("open"))
    for _ in range(30):
        pts = rng.uniform(-20, 20, (3, 2))
        legs = tuple(RouteLeg(k + 1, *pts[k], *pts[k + 1]) for k in range(2))
        path = traffic._path(Agent("a", *pts[0], legs))
        assert path is not None
        for _ in range(10):
            pick = rng.choice(path.uniq, int(rng.integers(0, 6)))
            cells_ = np.concatenate((pick, rng.integers(0, 10**6, 2)))  # and some off the route
            every = path.samples_touching(cells_)
            assert path.first_touching(cells_) == (int(every[0]) if len(every) else None)
            assert path.last_touching(cells_) == (int(every[-1]) if len(every) else None)
