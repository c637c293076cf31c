"""Generated fleets on the paper map, in full physics: random missions with swaps (two
robots each bound for the other's start) and shared goals (three robots bound for one
point). Derandomised: `make test` checks the same few fleets every run; `make fuzz` (or
ONTIME_FLEET_EXAMPLES) draws more."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.fabmap import load_map
from sim.fleetrun import crowded_fleet, simulate_fleet
from sim.traffic import TrafficParams

PAPER = load_map("paper")
EXAMPLES = int(os.environ.get("ONTIME_FLEET_EXAMPLES", "2"))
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
