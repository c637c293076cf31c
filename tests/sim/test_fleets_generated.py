"""Generated fleets on the paper map, in full physics: random missions with swaps (two
robots each bound for the other's start) and shared goals (three robots bound for one
point). Derandomised: `make test` checks the same few fleets every run; `make fuzz` (or
ONTIME_FLEET_EXAMPLES) draws more."""

from __future__ import annotations

import itertools
import math
import os
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.fabmap import load_map
from sim.fleetrun import FleetMission, FleetRobot, FleetSpec, crowded_fleet, simulate_fleet
from sim.traffic import TrafficParams
from sim.types import Disturbance, Pose, Waypoint

PAPER = load_map("paper")
EXAMPLES = int(os.environ.get("ONTIME_FLEET_EXAMPLES", "2"))
# the aisle streams (each a few minutes of wall time): only `make fuzz` (or
# ONTIME_STREAM_EXAMPLES) draws them; some still fail (docs/traffic.md, known faults)
STREAM_EXAMPLES = int(os.environ.get("ONTIME_STREAM_EXAMPLES", "0"))
MAX_ROBOTS = int(os.environ.get("ONTIME_FLEET_MAX_ROBOTS", "12"))  # `make fuzz`: 30
WORLD_S = 600.0


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    n=st.integers(10, max(10, MAX_ROBOTS)),
    seed=st.integers(0, 2**20),
    swaps=st.integers(1, 2),
    shared=st.integers(1, 2),
)
def test_generated_fleets_complete_apart_and_without_deadlock(
    n: int, seed: int, swaps: int, shared: int
) -> None:
    spec = crowded_fleet(PAPER, n, seed, swaps, shared)
    r = simulate_fleet(spec, PAPER, max_s=WORLD_S)
    assert r.collisions == []
    assert r.min_robot_gap_m >= TrafficParams().field_m
    assert [d for d in r.deadlocks if not d["broken"]] == []
    statuses = [(rid, m["status"]) for rid, o in r.robots.items() for m in o.missions]
    assert len(statuses) == len(spec.missions)
    assert [s for s in statuses if s[1] != "completed"] == [], statuses


# The narrow aisle of the paper map and spots beyond each of its ends (in the open, off
# the aisle): where the streams start and end.
P, Q = (50.0, 50.0), (90.0, 0.0)
NORTH_WEST = [(50, 57), (47.5, 53.1), (45, 56.25), (47, 58), (50, 60), (42, 46), (53, 58)]
SOUTH_EAST = [(90, -8), (97, -1), (104, 0.2), (111, 0.4), (90, -4), (118, 0.5), (125, 0.6)]


def aisle_streams(seed: int) -> FleetSpec:
    """1-4 robots beyond each end of the aisle, each through it to a spot beyond the other
    end (maybe another robot's start) and back; an obstacle steps in on 40 % of the first
    missions. Leg durations from 1.2 to 1.7 times the leg at 1 m/s, plus 4 s."""
    rng = random.Random(seed)
    n_west, n_east = rng.randint(1, 4), rng.randint(1, 4)
    west, east = rng.sample(NORTH_WEST, n_west), rng.sample(SOUTH_EAST, n_east)
    robots, missions = [], []

    def leg(a: tuple[float, float], b: tuple[float, float]) -> float:
        return max(6.0, math.dist(a, b) * rng.uniform(1.2, 1.7) + 4.0)

    for i, start in enumerate([*west, *east]):
        rid = f"r{i}"
        robots.append(FleetRobot(rid, Pose(*start, 0.0)))
        near, far_end = (P, Q) if start in west else (Q, P)
        far = rng.choice(SOUTH_EAST if start in west else NORTH_WEST)
        there = [(near, leg(start, near)), (far_end, leg(near, far_end)), (far, leg(far_end, far))]
        obstacles: tuple[Disturbance, ...] = ()
        if rng.random() < 0.4:
            obstacles = (
                Disturbance(
                    at_s=rng.uniform(5, 60),
                    width_m=0.8,
                    depth_m=0.8,
                    lifetime_s=rng.uniform(5, 60),
                    ahead_m=3.0,
                ),
            )
        back = [(far_end, leg(far, far_end)), (near, leg(far_end, near)), (start, leg(near, start))]
        for legs, dist in ((there, obstacles), (back, ())):
            wps = tuple(Waypoint(x, y, 0.0, d) for (x, y), d in legs)
            missions.append(FleetMission(rid, wps, disturbances=dist))
    return FleetSpec(tuple(robots), tuple(missions))


def _streams_complete_apart(seed: int) -> None:
    spec = aisle_streams(seed)
    r = simulate_fleet(spec, PAPER, max_s=900.0)
    assert r.collisions == []
    assert r.min_robot_gap_m >= TrafficParams().field_m
    assert [d for d in r.deadlocks if not d["broken"]] == []
    statuses = [(rid, m["status"]) for rid, o in r.robots.items() for m in o.missions]
    assert [s for s in statuses if s[1] != "completed"] == [], statuses


@pytest.mark.skipif(not STREAM_EXAMPLES, reason="make fuzz (ONTIME_STREAM_EXAMPLES) draws these")
@settings(
    max_examples=max(1, STREAM_EXAMPLES),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(seed=st.integers(0, 2**20))
def test_generated_streams_through_the_aisle_from_both_ends(seed: int) -> None:
    """Up to eight robots through the narrow aisle from both ends and back, their goals
    each other's starts at times, some meeting an obstacle on the way: every mission
    completes, with no collision, the protective field kept and no deadlock left."""
    _streams_complete_apart(seed)


def test_streams_that_knotted_in_the_spur_south_of_the_aisle() -> None:
    """Seed 0 stood still for good in the spur south of Q (three robots bound for one spot
    there, each with a mission back through the others); it completes since nothing is
    taken back for a robot the queue then refuses."""
    _streams_complete_apart(0)


def test_streams_that_knotted_at_the_north_west_mouth() -> None:
    """Seed 24 stood still for good north of P: a robot left its refuge for the point of
    its route it was told then, a robot bound the same way came up just behind that point,
    and each waited for the other (the one aside stopped by its lasers, the one behind
    refused the aisle for the one aside); it completes since a robot stopped on its way back
    turns to where the rules' way back now is."""
    _streams_complete_apart(24)


def test_streams_that_knotted_past_the_south_east_mouth() -> None:
    """Seed 21 stood still for good past the aisle's south-east mouth: a robot without a
    mission stood on the goal of one behind it, the fixtures 1 m north, a robot in a refuge
    2 m south and routes on its spot, with no straight way to a free spot; it completes
    since such a robot goes there by way of a point from which there is one."""
    _streams_complete_apart(21)


def placed_in_aisle(seed: int) -> FleetSpec:
    """2-4 robots put down inside the narrow aisle, at least 2.5 m apart, each sent out of
    its nearer or farther end (half the time each) and on to a spot beyond it."""
    rng = random.Random(seed)
    n = rng.randint(2, 4)
    length = math.dist(P, Q)
    while True:
        along = sorted(rng.uniform(4.0, length - 4.0) for _ in range(n))
        if all(b - a > 2.5 for a, b in itertools.pairwise(along)):
            break
    robots, missions = [], []
    for i, s in enumerate(along):
        at = (P[0] + (Q[0] - P[0]) * s / length, P[1] + (Q[1] - P[1]) * s / length)
        rid = f"r{i}"
        robots.append(FleetRobot(rid, Pose(*at, 0.0)))
        goals = [Q, rng.choice(SOUTH_EAST)] if rng.random() < 0.5 else [P, rng.choice(NORTH_WEST)]
        wps, prev = [], at
        for g in goals:
            wps.append(Waypoint(g[0], g[1], 0.0, max(6.0, math.dist(prev, g) * 1.3 + 4.0)))
            prev = g
        missions.append(FleetMission(rid, tuple(wps)))
    return FleetSpec(tuple(robots), tuple(missions))


@pytest.mark.parametrize("seed", [5, 7, 12])
def test_robots_put_down_inside_the_aisle_all_get_out(seed: int) -> None:
    """Robots put down inside the aisle, some bound through others: those facing another
    back out (seed 5, four robots, stood still for good while the way back of one backed
    out was not on its route: a robot without a mission was sent aside onto it, again and
    again); every mission completes, apart and without a deadlock."""
    r = simulate_fleet(placed_in_aisle(seed), PAPER, max_s=600.0)
    assert r.collisions == []
    assert r.min_robot_gap_m >= TrafficParams().field_m
    assert [d for d in r.deadlocks if not d["broken"]] == []
    statuses = [m["status"] for o in r.robots.values() for m in o.missions]
    assert statuses == ["completed"] * len(r.robots)
