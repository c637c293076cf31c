"""The grid of the shared world answers what the scan of every robot answered: the same
robots, in the same order, the boundary included."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.params import RobotParams
from sim.shared import RobotState, SharedWorld
from sim.spatial import FootprintGrid

RADIUS_M = 8.0  # [m] the service's view radius (laser range and 2 m)


def _state(rid: str, x: float, y: float) -> RobotState:
    return RobotState(rid, x, y, 0.0, 1.0, 0.0)


def _same_views(world: SharedWorld) -> int:
    """Assert `view` equals `view_by_scan` for every robot (the same objects, in the same
    order); return how many robots were seen in all."""
    seen = 0
    for rid in world.states:
        got, want = world.view(rid), world.view_by_scan(rid)
        assert [o.id for o in got] == [o.id for o in want], rid
        assert all(a is b for a, b in zip(got, want, strict=True))
        seen += len(got)
    return seen


def _scattered(rng: np.random.Generator, radius: float) -> tuple[float, float]:
    """A point anywhere, on a cell's edge or corner, or at the radius of the origin."""
    kind = rng.integers(4)
    if kind == 0:
        return float(rng.uniform(-40, 40)), float(rng.uniform(-40, 40))
    if kind == 1:  # on a cell edge
        return float(radius * rng.integers(-5, 6)), float(rng.uniform(-40, 40))
    if kind == 2:  # on a cell corner, or a hair off it
        eps = float(rng.choice([0.0, 1e-12, -1e-12, 5e-324]))
        return float(radius * rng.integers(-5, 6)) + eps, float(radius * rng.integers(-5, 6))
    a = float(rng.uniform(0, 2 * math.pi))  # at the radius of the robot at the origin
    return radius * math.cos(a), radius * math.sin(a)


@pytest.mark.parametrize("seed", range(6))
def test_view_equals_the_scan_of_every_robot_on_random_moves(seed: int) -> None:
    rng = np.random.default_rng(seed)
    world = SharedWorld(RobotParams(), RADIUS_M)
    ids = [f"r{i:03d}" for i in range(120)]
    world.update(_state("origin", 0.0, 0.0))
    seen = 0
    for _ in range(40):
        for rid in rng.choice(ids, 60):
            world.update(_state(str(rid), *_scattered(rng, RADIUS_M)))
        for rid in rng.choice(ids, 8):  # removed, and some put back later (at the end)
            world.remove(str(rid))
        world.remove("nobody")  # removing what is not there changes nothing
        seen += _same_views(world)
    assert seen > 1000  # the case is not empty: robots do see each other


def test_robots_moving_in_small_steps_across_cells() -> None:
    """Moved in place, a robot leaves its cell and enters the next without being lost."""
    world = SharedWorld(RobotParams(), RADIUS_M)
    rng = np.random.default_rng(7)
    pos = rng.uniform(-20, 20, (60, 2))
    vel = rng.uniform(-1, 1, (60, 2))
    for k in range(300):
        pos += 0.1 * vel
        for i, (x, y) in enumerate(pos):
            world.update(RobotState(f"m{i}", float(x), float(y), 0.0, 1.0, 0.1 * k))
        if k % 10 == 0:
            _same_views(world)


def test_at_the_radius_as_the_scan_decides() -> None:
    """Robots exactly at the view radius: in where the scan's `dx ** 2 + dy ** 2 <= r ** 2`
    says in, out where it says out; among them the points where a square taken as
    `dx * dx` (as arrays take it) would decide the other way."""
    world = SharedWorld(RobotParams(), RADIUS_M)
    me_x, me_y = 3.0, -5.0
    world.update(_state("me", me_x, me_y))
    r2 = RADIUS_M**2
    rng = np.random.default_rng(3)
    inside = outside = 0
    split: list[tuple[float, float, bool]] = []
    for k in range(200_000):
        a = float(rng.uniform(0.0, 2 * math.pi))
        x, y = me_x + RADIUS_M * math.cos(a), me_y + RADIUS_M * math.sin(a)
        dx, dy = x - me_x, y - me_y
        scan_says = dx**2 + dy**2 <= r2
        if scan_says != (dx * dx + dy * dy <= r2):
            split.append((x, y, scan_says))
        elif k % 500:
            continue  # keep every 500th ordinary point, and each split one
        inside += scan_says
        outside += not scan_says
        world.update(_state(f"o{k}", x, y))
    assert inside > 0 and outside > 0 and split
    got = world.view("me")  # hundreds of candidates: decided in arrays
    assert [o.id for o in got] == [o.id for o in world.view_by_scan("me")]
    assert len(got) == inside
    for x, y, scan_says in split:  # one candidate: decided one by one
        alone = SharedWorld(RobotParams(), RADIUS_M)
        alone.update(_state("me", me_x, me_y))
        alone.update(_state("it", x, y))
        assert (alone.view("me") != []) == scan_says


def test_the_order_is_that_of_first_arrival_and_a_return_goes_last() -> None:
    world = SharedWorld(RobotParams(), RADIUS_M)
    for rid, x in (("c", 1.0), ("a", 2.0), ("b", -1.0), ("me", 0.0)):
        world.update(_state(rid, x, 0.0))
    world.update(_state("c", 0.5, 0.5))  # moved: keeps its place
    assert [o.id for o in world.view("me")] == ["robot:c", "robot:a", "robot:b"]
    world.remove("a")
    world.update(_state("a", 2.0, 0.0))  # back: now the last
    assert [o.id for o in world.view("me")] == ["robot:c", "robot:b", "robot:a"]
    assert world.view("nobody") == []


def test_points_that_are_not_finite_are_seen_by_none_and_see_none() -> None:
    world = SharedWorld(RobotParams(), RADIUS_M)
    world.update(_state("me", 0.0, 0.0))
    world.update(_state("lost", math.nan, 0.0))
    world.update(_state("far", math.inf, math.inf))
    assert world.view("me") == [] == world.view_by_scan("me")
    assert world.view("lost") == [] == world.view_by_scan("lost")
    world.update(_state("lost", 1.0, 1.0))  # found again: in its cell
    assert [o.id for o in world.view("me")] == ["robot:lost"]
    _same_views(world)


def test_the_grid_grows_and_reuses_rows() -> None:
    grid = FootprintGrid(2.0)
    for i in range(500):
        grid.put(f"k{i}", float(i % 25), float(i // 25))
    assert len(grid) == 500
    for i in range(0, 500, 2):
        grid.remove(f"k{i}")
    for i in range(0, 500, 2):
        grid.put(f"n{i}", -float(i % 25), -float(i // 25))
    assert len(grid) == 500 and "n0" in grid and "k0" not in grid
    keys = list(grid)
    assert keys[:3] == ["k1", "k3", "k5"] and keys[-1] == "n498"
    want = [k for k in keys if k.startswith("k")]
    pts = {f"k{i}": (float(i % 25), float(i // 25)) for i in range(1, 500, 2)}
    got = grid.within(12.0, 10.0, 3.0)
    assert got == [k for k in want if math.dist(pts[k], (12.0, 10.0)) <= 3.0]


def test_a_cell_size_that_is_not_a_length_is_refused() -> None:
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="cell_m"):
            FootprintGrid(bad)


_coord = st.floats(-30.0, 30.0, allow_nan=False) | st.sampled_from([0.0, -8.0, 8.0, 16.0])


@settings(max_examples=150, deadline=None)
@given(
    moves=st.lists(
        st.tuples(st.integers(0, 15), _coord, _coord, st.booleans()), min_size=1, max_size=80
    ),
    radius=st.sampled_from([RADIUS_M, 6.97, 0.5, 3.0]),
)
def test_view_equals_the_scan_for_any_sequence_of_moves(
    moves: list[tuple[int, float, float, bool]], radius: float
) -> None:
    world = SharedWorld(RobotParams(), radius)
    for i, x, y, gone in moves:
        if gone:
            world.remove(f"r{i}")
        else:
            world.update(_state(f"r{i}", x, y))
        _same_views(world)
