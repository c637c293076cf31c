"""Label placement: no two labels overlap at the overview camera; near ones merge."""

from __future__ import annotations

import itertools

import numpy as np

from web.labels import MAX_LINES, LabelItem, Marker, Overview, _marker_extent, declutter, extent

# the overview of the paper's floor (about 170 m across), as web/scene.py sets it
SPAN_M = 170.0
OVERVIEW = Overview.of(float(np.hypot(0.5 * SPAN_M, 0.55 * SPAN_M)), 0.55 * SPAN_M)


def overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]


def robots(points: list[tuple[float, float]]) -> list[LabelItem]:
    return [LabelItem(f"robot:r{i}", f"scenario-{i}", x, y, 3.4) for i, (x, y) in enumerate(points)]


def test_far_apart_labels_sit_above_their_points() -> None:
    groups = declutter(robots([(0.0, 0.0), (120.0, 0.0), (0.0, 100.0)]), OVERVIEW)
    assert [g.anchor for g in groups] == ["bottom-center"] * 3
    assert [g.keys for g in groups] == [("robot:r0",), ("robot:r1",), ("robot:r2",)]


def test_two_robots_side_by_side_get_two_labels_that_do_not_overlap() -> None:
    groups = declutter(robots([(50.0, 50.0), (50.5, 50.0)]), OVERVIEW)
    assert len(groups) == 2
    assert groups[0].anchor == "bottom-center" and groups[1].anchor != "bottom-center"
    assert not overlap(extent(groups[0], OVERVIEW), extent(groups[1], OVERVIEW))


def test_a_crowd_at_one_point_becomes_one_label_listing_them() -> None:
    items = robots([(10.0, 10.0)] * 9)
    groups = declutter(items, OVERVIEW)
    assert sum(len(g.keys) for g in groups) == 9
    merged = max(groups, key=lambda g: len(g.keys))
    lines = merged.text.split("\n")
    assert len(lines) <= MAX_LINES
    if len(merged.keys) > MAX_LINES:
        assert lines[-1] == f"+{len(merged.keys) - MAX_LINES + 1} more"


def test_a_label_keeps_its_previous_place_when_that_is_free() -> None:
    items = robots([(50.0, 50.0), (50.5, 50.0)])
    first = declutter(items, OVERVIEW)
    kept = declutter(items, OVERVIEW, {g.keys[0]: g.anchor for g in first})
    assert [g.anchor for g in kept] == [g.anchor for g in first]
    # above its point first, whatever it had; blocked there, the place it had before
    moved = declutter(items, OVERVIEW, {"robot:r0": "top-center", "robot:r1": "top-center"})
    assert [g.anchor for g in moved] == ["bottom-center", "top-center"]


def test_a_label_does_not_cover_a_robots_marker_when_it_can_sit_elsewhere() -> None:
    robot = Marker(30.0, 30.0, 0.62, 13.0)
    # an obstacle just in front of the robot: above its point the label would cover the dot
    obstacle = LabelItem("obstacle:o1", "obstacle o1", 30.0, 27.0, 1.25, 0.8)
    (free,) = declutter([obstacle], OVERVIEW)
    assert overlap(extent(free, OVERVIEW), _marker_extent(robot, OVERVIEW))
    (placed,) = declutter([obstacle], OVERVIEW, markers=[robot])
    assert placed.anchor != "bottom-center"
    assert not overlap(extent(placed, OVERVIEW), _marker_extent(robot, OVERVIEW))


def test_no_two_labels_overlap_whatever_the_crowd() -> None:
    """Seeded random fleets and obstacles on the floor, some in clusters."""
    rng = np.random.default_rng(12)
    for _ in range(40):
        n = int(rng.integers(2, 40))
        centre = rng.uniform(0, SPAN_M, size=2)
        near = centre + rng.normal(0, 3.0, (n, 2))
        pts = np.where(rng.random((n, 1)) < 0.5, near, rng.uniform(0, SPAN_M, (n, 2)))
        items = [
            LabelItem(f"k{i}", "obstacle m-5a2a66466548-d0" if i % 3 else f"amr-{i}",
                      float(x), float(y), 1.25 if i % 3 else 2.4, 0.8 if i % 3 else 0.95)
            for i, (x, y) in enumerate(pts)
        ]  # fmt: skip
        groups = declutter(items, OVERVIEW)
        assert sorted(k for g in groups for k in g.keys) == sorted(i.key for i in items)
        for a, b in itertools.combinations(groups, 2):
            assert not overlap(extent(a, OVERVIEW), extent(b, OVERVIEW)), (a, b)
