"""The fab map, ray casting, the corner lasers and the free space beside the path."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.types import Pose, Rect
from sim.world import (
    CLEARANCE_CAP_M,
    FabMap,
    LaserRig,
    RectSet,
    builtin_map_names,
    lateral_clearance,
    load_map,
    map_from_dict,
    unexplained_hits,
)

SQRT2 = math.sqrt(2.0)


def cast_one(rects: list[Rect], origin: tuple[float, float], heading: float, rng: float = 6.0):
    rs = RectSet.from_rects(rects)
    d = np.array([[math.cos(heading), math.sin(heading)]])
    return float(rs.cast(np.array([origin], dtype=float), d, rng)[0])


def reference_cast(rects: list[Rect], origin: np.ndarray, direction: np.ndarray, rng: float):
    """Slow scalar reference: 0 from inside, else the nearest crossing of any edge."""
    best = rng
    for r in rects:
        if r.contains(origin[0], origin[1]):
            return 0.0
        corners = r.corners()
        for k in range(4):
            a = np.array(corners[k])
            b = np.array(corners[(k + 1) % 4])
            edge = b - a
            denom = direction[0] * -edge[1] + direction[1] * edge[0]  # det [dir, -edge]
            if abs(denom) < 1e-15:
                continue
            rel = a - origin
            t = (rel[0] * -edge[1] + rel[1] * edge[0]) / denom
            u = (direction[0] * rel[1] - direction[1] * rel[0]) / denom
            if t >= 0.0 and -1e-12 <= u <= 1.0 + 1e-12:
                best = min(best, t)
    return best


def random_scene(rng: np.random.Generator, n: int) -> list[Rect]:
    return [
        Rect(
            float(rng.uniform(-8, 8)),
            float(rng.uniform(-8, 8)),
            float(rng.uniform(0.2, 4)),
            float(rng.uniform(0.2, 4)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        for _ in range(n)
    ]


# --------------------------------------------------------------------------- ray casting


class TestCastKnownGeometry:
    box = Rect(5.0, 0.0, 2.0, 2.0)  # x in [4, 6], y in [-1, 1]

    def test_axis_aligned_box_straight_ahead(self) -> None:
        assert cast_one([self.box], (0.0, 0.0), 0.0) == pytest.approx(4.0, abs=1e-12)

    def test_axis_aligned_box_off_centre_along_an_axis(self) -> None:
        # The ray's y component is exactly 0: the parallel slab must not produce nan.
        assert cast_one([self.box], (0.0, 0.5), 0.0) == pytest.approx(4.0, abs=1e-12)
        assert cast_one([self.box], (5.0, -3.0), math.pi / 2) == pytest.approx(2.0, abs=1e-12)

    def test_oblique_ray_into_axis_aligned_box(self) -> None:
        # From (0, 0) at atan(0.5/4): enters the face x = 4 at y = 0.5.
        heading = math.atan2(0.5, 4.0)
        expected = math.hypot(4.0, 0.5)
        assert cast_one([self.box], (0.0, 0.0), heading) == pytest.approx(expected, abs=1e-12)

    def test_rotated_box(self) -> None:
        diamond = Rect(5.0, 0.0, 2.0, 2.0, yaw=math.pi / 4)  # |x - 5| + |y| <= sqrt 2
        assert cast_one([diamond], (0.0, 0.0), 0.0) == pytest.approx(5.0 - SQRT2, abs=1e-12)
        assert cast_one([diamond], (0.0, 0.5), 0.0) == pytest.approx(5.5 - SQRT2, abs=1e-12)
        bar = Rect(3.0, 4.0, 4.0, 1.0, yaw=math.atan2(4.0, 3.0))  # pointing at the origin
        assert cast_one([bar], (0.0, 0.0), bar.yaw) == pytest.approx(3.0, abs=1e-12)

    def test_ray_missing(self) -> None:
        assert cast_one([self.box], (0.0, 1.5), 0.0) == 6.0
        assert cast_one([self.box], (0.0, 0.0), math.pi) == 6.0  # box behind the ray
        assert cast_one([self.box], (0.0, 0.0), math.pi / 2) == 6.0

    def test_ray_from_inside_is_zero(self) -> None:
        assert cast_one([self.box], (5.0, 0.2), 1.0) == 0.0
        assert cast_one([self.box], (4.0, 0.0), 0.0) == 0.0  # on the edge

    def test_range_cap(self) -> None:
        far = Rect(12.0, 0.0, 2.0, 2.0)
        assert cast_one([far], (0.0, 0.0), 0.0, rng=6.0) == 6.0
        assert cast_one([far], (0.0, 0.0), 0.0, rng=20.0) == pytest.approx(11.0)

    def test_grazing_an_edge_is_finite(self) -> None:
        d = cast_one([self.box], (0.0, 1.0), 0.0)
        assert d in (pytest.approx(4.0), 6.0)

    def test_nearest_of_several_wins(self) -> None:
        rects = [Rect(9.0, 0.0, 2.0, 2.0), self.box, Rect(2.0, 3.0, 1.0, 1.0)]
        assert cast_one(rects, (0.0, 0.0), 0.0) == pytest.approx(4.0)

    def test_empty_set_misses(self) -> None:
        out = RectSet.from_rects([]).cast(np.zeros((3, 2)), np.tile([1.0, 0.0], (3, 1)), 6.0)
        assert out.tolist() == [6.0, 6.0, 6.0]

    def test_shapes_are_checked(self) -> None:
        rs = RectSet.from_rects([self.box])
        with pytest.raises(ValueError, match=r"\(N, 2\)"):
            rs.cast(np.zeros((3, 2)), np.zeros((2, 2)), 6.0)
        with pytest.raises(ValueError, match="max_range_m"):
            rs.cast(np.zeros((1, 2)), np.array([[1.0, 0.0]]), 0.0)


def test_cast_matches_scalar_reference_on_random_scenes() -> None:
    rng = np.random.default_rng(20240611)
    for _ in range(40):
        rects = random_scene(rng, int(rng.integers(1, 25)))
        rs = RectSet.from_rects(rects)
        n = 64
        origins = rng.uniform(-10, 10, (n, 2))
        angles = rng.uniform(-math.pi, math.pi, n)
        directions = np.stack((np.cos(angles), np.sin(angles)), axis=1)
        max_range = float(rng.uniform(1, 15))
        got = rs.cast(origins, directions, max_range)
        want = [
            reference_cast(rects, o, d, max_range) for o, d in zip(origins, directions, strict=True)
        ]
        np.testing.assert_allclose(got, want, atol=1e-9)


coord = st.floats(-10, 10, allow_nan=False)
size = st.floats(0.05, 5, allow_nan=False)
angle = st.floats(-4, 4, allow_nan=False)
rect_st = st.builds(Rect, coord, coord, size, size, angle)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.lists(rect_st, min_size=1, max_size=8), coord, coord, angle, st.floats(0.5, 20))
def test_cast_hits_a_boundary_and_crosses_nothing_before(
    rects: list[Rect], x: float, y: float, heading: float, max_range: float
) -> None:
    rs = RectSet.from_rects(rects)
    direction = np.array([math.cos(heading), math.sin(heading)])
    d = float(rs.cast(np.array([[x, y]]), direction[None, :], max_range)[0])
    assert math.isfinite(d)
    assert 0.0 <= d <= max_range
    if d < max_range:  # the hit point is on some rectangle
        point = np.array([x, y]) + d * direction
        assert float(rs.distance(point[None, :])[0]) <= 1e-9 * (1 + d)
    if d == 0.0:  # starts inside or on an edge
        assert any(r.contains(x, y, margin=1e-9) for r in rects)
        return
    for f in np.linspace(0.0, 1.0, 25)[:-1]:  # nothing strictly inside before the hit
        px, py = x + f * d * direction[0], y + f * d * direction[1]
        assert not any(r.contains(px, py, margin=-1e-7) for r in rects)


def test_near_keeps_every_rectangle_a_ray_can_reach() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        rects = random_scene(rng, 300)
        rects = [Rect(r.cx * 10, r.cy * 10, r.length_m, r.width_m, r.yaw) for r in rects]
        rs = RectSet.from_rects(rects)
        x, y = rng.uniform(-60, 60, 2)
        culled = rs.near(float(x), float(y), 6.0)
        assert len(culled) < len(rs)
        angles = np.linspace(-math.pi, math.pi, 64, endpoint=False)
        directions = np.stack((np.cos(angles), np.sin(angles)), axis=1)
        origins = np.tile([x, y], (64, 1))
        np.testing.assert_array_equal(
            culled.cast(origins, directions, 6.0), rs.cast(origins, directions, 6.0)
        )


def test_subset_by_mask_or_index() -> None:
    rects = [Rect(float(i), 0.0, 0.5, 0.5 + i) for i in range(5)]
    rs = RectSet.from_rects(rects)
    by_mask = rs.subset(np.array([False, True, False, True, False]))
    by_index = rs.subset(np.array([1, 3]))
    for part in (by_mask, by_index):
        np.testing.assert_allclose(part.centers, [[1.0, 0.0], [3.0, 0.0]])
        np.testing.assert_allclose(part.half_sizes, [[0.25, 0.75], [0.25, 1.75]])
    assert not rs.centers.flags.writeable  # packed once, read-only


def test_merged_sees_both_sets() -> None:
    a = RectSet.from_rects([Rect(5.0, 0.0, 2.0, 2.0)])
    b = RectSet.from_rects([Rect(0.0, 3.0, 1.0, 1.0), Rect(-7.0, 0.0, 1.0, 1.0)])
    both = a.merged(b)
    assert len(both) == 3
    d = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    np.testing.assert_allclose(both.cast(np.zeros((3, 2)), d, 10.0), [4.0, 2.5, 6.5])
    np.testing.assert_allclose(both.half_sizes[1:], [[0.5, 0.5], [0.5, 0.5]])


def test_distances_to_rectangles() -> None:
    rs = RectSet.from_rects([Rect(0.0, 0.0, 2.0, 2.0), Rect(10.0, 0.0, 2.0, 2.0, yaw=math.pi / 4)])
    points = np.array([[0.0, 0.0], [3.0, 0.0], [4.0, 5.0], [10.0 - SQRT2 - 1.0, 0.0]])
    d = rs.distances(points)
    np.testing.assert_allclose(d[0], [0.0, 2.0, 5.0, 10.0 - SQRT2 - 2.0])
    assert d[1, 3] == pytest.approx(1.0)
    np.testing.assert_allclose(rs.distance(points), d.min(axis=0))


def test_segment_distances_match_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    for _ in range(30):
        rects = random_scene(rng, 6)
        rs = RectSet.from_rects(rects)
        p0, p1 = rng.uniform(-10, 10, 2), rng.uniform(-10, 10, 2)
        got = rs.segment_distances(p0, p1)
        samples = p0 + np.linspace(0, 1, 4001)[:, None] * (p1 - p0)
        sampled = rs.distances(samples).min(axis=1)
        step = float(np.linalg.norm(p1 - p0)) / 4000
        assert np.all(got <= sampled + 1e-9)
        assert np.all(got >= sampled - step)


# --------------------------------------------------------------------------- fab map


def small_map(**overrides: object) -> dict[str, object]:
    data: dict[str, object] = {
        "name": "bay",
        "bounds": [0.0, 0.0, 20.0, 10.0],
        "fixtures": [
            {
                "name": "etch 1",
                "kind": "equipment",
                "cx": 5.0,
                "cy": 5.0,
                "length_m": 2.0,
                "width_m": 1.0,
                "yaw": 0.0,
            },
            {
                "name": "wall",
                "kind": "wall",
                "cx": 15.0,
                "cy": 5.0,
                "length_m": 0.2,
                "width_m": 6.0,
                "yaw": 0.3,
            },
        ],
    }
    data.update(overrides)
    return data


def with_fixture(index: int, **changes: object) -> dict[str, object]:
    data = small_map()
    fixtures = [dict(f) for f in data["fixtures"]]  # type: ignore[union-attr]
    fixtures[index].update(changes)
    data["fixtures"] = fixtures
    return data


@pytest.mark.parametrize(
    ("data", "words"),
    [
        (small_map(colour="blue"), ["unknown key", "'colour'"]),
        ({"name": "bay", "fixtures": []}, ["missing", "'bounds'"]),
        (small_map(name=""), ["name"]),
        (small_map(bounds=[0.0, 0.0, 20.0]), ["bounds"]),
        (small_map(bounds=[20.0, 0.0, 0.0, 10.0]), ["bounds", "xmin < xmax"]),
        (small_map(bounds=[0.0, 0.0, float("inf"), 10.0]), ["bounds[2]", "finite"]),
        (small_map(bounds=[0.0, "0", 20.0, 10.0]), ["bounds[1]", "number"]),
        (small_map(fixtures={"a": 1}), ["fixtures", "list"]),
        (with_fixture(1, width_m=-1.0), ["fixtures[1]", "width_m", "positive"]),
        (with_fixture(0, length_m=0.0), ["fixtures[0]", "length_m", "positive"]),
        (with_fixture(0, cx="5"), ["fixtures[0].cx", "number"]),
        (with_fixture(0, cy=float("nan")), ["fixtures[0].cy", "finite"]),
        (with_fixture(0, yaw=True), ["fixtures[0].yaw", "number"]),
        (with_fixture(0, kind="robot"), ["fixtures[0].kind", "equipment", "'robot'"]),
        (with_fixture(1, height_m=3.0), ["fixtures[1]", "unknown key", "'height_m'"]),
        (with_fixture(0, cx=19.5), ["fixtures[0]", "'etch 1'", "outside", "bounds"]),
        (with_fixture(0, name=3), ["fixtures[0].name", "string"]),
    ],
)
def test_map_validation_names_the_bad_field(data: object, words: list[str]) -> None:
    with pytest.raises(ValueError) as exc:
        map_from_dict(data, "test map")
    message = str(exc.value)
    assert message.startswith("test map: ")
    for word in words:
        assert word in message


def test_missing_fixture_key_is_named() -> None:
    data = small_map()
    del data["fixtures"][0]["width_m"]  # type: ignore[index]
    with pytest.raises(ValueError, match=r"fixtures\[0\]: missing key\(s\) 'width_m'"):
        map_from_dict(data)


def test_yaw_defaults_to_zero() -> None:
    data = small_map()
    del data["fixtures"][0]["yaw"]  # type: ignore[index]
    assert map_from_dict(data).fixtures[0].yaw == 0.0


def test_fab_map_constructed_in_code_is_validated() -> None:
    with pytest.raises(ValueError, match=r"fixtures\[0\] \('x'\)\.width_m"):
        FabMap("m", (0.0, 0.0, 10.0, 10.0), (Rect(5.0, 5.0, 1.0, -1.0, name="x"),))


def test_to_dict_round_trips() -> None:
    for m in (map_from_dict(small_map()), load_map("paper"), load_map("open")):
        again = map_from_dict(json.loads(json.dumps(m.to_dict())))
        assert again == m
        assert again.to_dict() == m.to_dict()
    assert map_from_dict(small_map()).to_dict() == small_map()


def test_builtin_maps_load() -> None:
    assert set(builtin_map_names()) >= {"open", "paper"}
    open_map = load_map("open")
    assert open_map.name == "open"
    assert open_map.bounds == (-150.0, -150.0, 150.0, 150.0)
    assert open_map.fixtures == ()
    paper = load_map("paper")
    assert paper.name == "paper"
    assert paper.bounds == (-10.0, -12.0, 160.0, 62.0)
    assert {f.kind for f in paper.fixtures} == {"equipment", "wall"}
    assert len(paper.rects) == len(paper.fixtures) + 4  # and the boundary walls


def test_unknown_builtin_name_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown map 'fab9'") as exc:
        load_map("fab9")
    assert "open" in str(exc.value) and "paper" in str(exc.value)


def test_load_map_from_a_file(tmp_path: Path) -> None:
    path = tmp_path / "bay.json"
    path.write_text(json.dumps(small_map()))
    assert load_map(str(path)) == map_from_dict(small_map())
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "bay",\n "bounds": [0, 0, 1, 1],\n "fixtures": [}')
    with pytest.raises(ValueError, match=r"bad\.json.*not valid JSON.*line 3"):
        load_map(str(bad))
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(with_fixture(0, width_m=0)))
    with pytest.raises(ValueError, match=r"wrong\.json.*fixtures\[0\].*width_m"):
        load_map(str(wrong))


def test_is_free() -> None:
    m = map_from_dict(small_map())  # etch 1: x in [4, 6], y in [4.5, 5.5]
    assert m.is_free(2.0, 2.0)
    assert not m.is_free(5.0, 5.0)
    assert not m.is_free(6.0, 5.0)  # on the edge
    assert m.is_free(6.4, 5.0, margin=0.3)
    assert not m.is_free(6.2, 5.0, margin=0.3)
    assert not m.is_free(-1.0, 5.0)  # off the floor
    assert not m.is_free(0.2, 5.0, margin=0.3)  # too near its edge
    assert not m.is_free(15.0, 5.0)  # inside the rotated wall


def test_segment_is_free() -> None:
    m = map_from_dict(small_map())
    assert m.segment_is_free((1.0, 2.0), (10.0, 2.0), 0.5)
    assert not m.segment_is_free((1.0, 5.0), (10.0, 5.0), 0.1)  # through etch 1
    assert m.segment_is_free((1.0, 6.1), (10.0, 6.1), 0.5)  # 0.6 m above it
    assert not m.segment_is_free((1.0, 6.1), (10.0, 6.1), 0.7)
    # Rounded ends: passing a corner diagonally is judged by the true distance.
    assert m.segment_is_free((6.5, 6.5), (8.0, 8.0), 0.7)  # 0.707 m from corner (6, 5.5)
    assert not m.segment_is_free((1.0, 2.0), (25.0, 2.0), 0.5)  # leaves the floor
    assert not m.segment_is_free((1.0, 0.3), (10.0, 0.3), 0.5)  # too near its edge
    assert not m.segment_is_free((12.0, 5.0), (18.0, 5.0), 0.2)  # through the wall
    with pytest.raises(ValueError, match="half_width_m"):
        m.segment_is_free((1.0, 2.0), (2.0, 2.0), -1.0)


# --------------------------------------------------------------------------- lasers


def test_rig_beams_start_at_the_corners_and_point_outwards() -> None:
    rig = LaserRig()
    assert rig.n_beams == 64
    pose = Pose(3.0, -2.0, 0.7)
    chassis = Rect(pose.x, pose.y, 0.80, 0.55, pose.theta)
    scan = rig.scan(pose, RectSet.from_rects([]), None)
    for k, corner in enumerate(chassis.corners()):
        beams = scan.scanner == k
        assert beams.sum() == 16
        np.testing.assert_allclose(scan.origins[beams], np.tile(corner, (16, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(scan.directions, axis=1), 1.0)
    ahead = scan.origins + 0.05 * scan.directions
    assert not any(chassis.contains(x, y, margin=-1e-9) for x, y in ahead)
    # Each fan spans 270° about its corner's outward bisector.
    local = rig.directions_robot
    for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
        fan = local[rig.scanner == k]
        bisector = np.array([sx, sy]) / SQRT2
        off = np.degrees(np.arccos(np.clip(fan @ bisector, -1, 1)))
        assert off.max() == pytest.approx(135.0)
        assert off.min() < 10.0


def test_rig_is_a_value() -> None:
    assert LaserRig() == LaserRig()
    assert LaserRig(max_range_m=8.0) != LaserRig()
    assert len({LaserRig(), LaserRig()}) == 1
    assert LaserRig(beams_per_scanner=20).n_beams == 80


def test_rig_ranges_and_hit_points_in_a_room() -> None:
    room = FabMap("room", (-5.0, -5.0, 5.0, 5.0))
    rig = LaserRig(beams_per_scanner=24, max_range_m=6.0)
    scan = rig.scan(Pose(0.0, 0.0, 0.0), room.rects, None)
    assert scan.ranges_m.shape == (96,)
    assert scan.points.shape == (96, 2)
    hit_points = scan.points[scan.hit]
    on_wall = np.isclose(np.abs(hit_points).max(axis=1), 5.0)
    assert on_wall.all()
    assert np.all(scan.ranges_m[~scan.hit] == 6.0)
    assert scan.hit.sum() > 0 and (~scan.hit).sum() > 0  # the room's corners are > 6 m away


def test_range_noise_has_the_configured_sigma() -> None:
    room = FabMap("room", (-4.0, -3.0, 4.0, 3.0))
    rig = LaserRig(range_sigma_m=0.01)
    rng = np.random.default_rng(42)
    pose = Pose(0.3, -0.2, 0.4)
    exact = rig.scan(pose, room.rects, None)
    assert exact.hit.all()
    errors = np.concatenate(
        [rig.scan(pose, room.rects, rng).ranges_m - exact.ranges_m for _ in range(300)]
    )
    n = errors.size
    assert abs(errors.mean()) < 4 * 0.01 / math.sqrt(n)
    assert errors.std() == pytest.approx(0.01, rel=0.05)
    again = rig.scan(pose, room.rects, np.random.default_rng(42))
    first = rig.scan(pose, room.rects, np.random.default_rng(42))
    np.testing.assert_array_equal(again.ranges_m, first.ranges_m)  # seeded, deterministic


def test_noise_leaves_misses_at_range() -> None:
    rig = LaserRig(range_sigma_m=0.05)
    scan = rig.scan(Pose(0.0, 0.0), load_map("open").rects, np.random.default_rng(0))
    assert not scan.hit.any()
    assert np.all(scan.ranges_m == rig.max_range_m)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("beams_per_scanner", 0),
        ("max_range_m", -1.0),
        ("range_sigma_m", -0.1),
        ("chassis_length_m", 0.0),
        ("fov_rad", 7.0),
    ],
)
def test_rig_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"LaserRig.{field}"):
        LaserRig(**{field: value})


def test_unexplained_hits_marks_a_box_not_in_the_map() -> None:
    fab = map_from_dict(
        small_map(bounds=[-6.0, -6.0, 6.0, 6.0], fixtures=[small_map()["fixtures"][0]])  # type: ignore[index]
    )  # one tool at (5, 5), walls at +-6
    cart = Rect(0.0, 2.5, 1.0, 1.0, yaw=0.2, kind="obstacle", name="cart")
    world = fab.rects.merged(RectSet.from_rects([cart]))
    rig = LaserRig(beams_per_scanner=24)
    scan = rig.scan(Pose(0.0, 0.0, 0.3), world, np.random.default_rng(1))
    marked = unexplained_hits(scan, fab.rects)
    on_cart = RectSet.from_rects([cart]).distance(scan.points) < 0.05
    assert marked.sum() >= 3
    np.testing.assert_array_equal(marked, scan.hit & on_cart)
    # The map and its walls alone explain everything.
    quiet = rig.scan(Pose(0.0, 0.0, 0.3), fab.rects, np.random.default_rng(1))
    assert quiet.hit.sum() > 20
    assert not unexplained_hits(quiet, fab.rects).any()


def test_unexplained_hits_tolerance() -> None:
    fab = FabMap("room", (-5.0, -5.0, 5.0, 5.0))
    shifted = FabMap("room", (-4.8, -4.8, 4.8, 4.8))  # the real walls stand 0.2 m in
    scan = LaserRig().scan(Pose(1.0, 0.0), shifted.rects, None)
    assert scan.hit.sum() > 20
    assert unexplained_hits(scan, fab.rects, tol_m=0.08)[scan.hit].all()
    assert not unexplained_hits(scan, fab.rects, tol_m=0.3).any()
    # Beyond the floor's edge is wall: a hit there is explained.
    wider = FabMap("room", (-5.2, -5.2, 5.2, 5.2))
    assert not unexplained_hits(LaserRig().scan(Pose(1.0, 0.0), wider.rects, None), fab.rects).any()


# --------------------------------------------------------------------------- free space


class TestLateralClearance:
    # A tool 2 m to the left of the x axis, s in [4, 8].
    fab = FabMap(
        "strip",
        (-50.0, -20.0, 50.0, 20.0),
        (Rect(6.0, 3.0, 4.0, 2.0, name="tool"), Rect(20.0, 0.0, 1.0, 1.0, name="on path")),
    )

    def test_box_on_the_left(self) -> None:
        assert lateral_clearance(self.fab, (0.0, 0.0), 0.0, 3.0, 5.0, 0.0, 1) == 2.0
        assert lateral_clearance(self.fab, (0.0, 0.0), 0.0, 3.0, 5.0, 0.5, 1) == 1.5
        # Nothing else on the left in that window: the bounds at y = 20.
        assert lateral_clearance(self.fab, (0.0, 0.0), 0.0, 0.0, 3.9, 0.0, 1) == 20.0
        # To the right, only the bounds at y = -20.
        assert lateral_clearance(self.fab, (0.0, 0.0), 0.0, 3.0, 5.0, 0.0, -1) == 20.0

    def test_path_frame_follows_origin_and_heading(self) -> None:
        # Facing -x from (10, 0): the tool is now on the right, at s in [2, 6].
        assert lateral_clearance(self.fab, (10.0, 0.0), math.pi, 2.0, 3.0, 0.0, -1) == (
            pytest.approx(2.0)
        )
        assert lateral_clearance(self.fab, (10.0, 0.0), math.pi, 2.0, 3.0, 0.0, 1) == (
            pytest.approx(20.0)
        )

    def test_straddling_fixture_gives_zero(self) -> None:
        assert lateral_clearance(self.fab, (0.0, 0.0), 0.0, 19.0, 21.0, 0.0, 1) == 0.0
        assert lateral_clearance(self.fab, (0.0, 0.0), 0.0, 19.0, 21.0, 0.0, -1) == 0.0
        assert lateral_clearance(self.fab, (0.0, 0.0), 0.0, 19.0, 21.0, 0.6, 1) == (
            pytest.approx(20.0 - 0.6)
        )

    def test_rotated_fixture_is_clipped_exactly(self) -> None:
        # A diamond whose lower vertex is at (0, 2): at s = +-1 its edge is at e = 3.
        diamond = Rect(0.0, 2.0 + SQRT2, 2.0, 2.0, yaw=math.pi / 4)
        fab = FabMap("d", (-30.0, -30.0, 30.0, 30.0), (diamond,))
        assert lateral_clearance(fab, (0.0, 0.0), 0.0, -0.5, 0.5, 0.0, 1) == pytest.approx(2.0)
        assert lateral_clearance(fab, (0.0, 0.0), 0.0, 1.0, 1.2, 0.0, 1) == pytest.approx(3.0)
        assert lateral_clearance(fab, (0.0, 0.0), 0.0, -1.2, -1.0, 0.0, 1) == pytest.approx(3.0)
        assert lateral_clearance(fab, (0.0, 0.0), 0.0, 1.0, 1.0, 0.0, 1) == pytest.approx(3.0)

    def test_capped_and_finite(self) -> None:
        huge = FabMap("huge", (-1e5, -1e5, 1e5, 1e5))
        assert lateral_clearance(huge, (0.0, 0.0), 0.3, 0.0, 5.0, 0.0, 1) == CLEARANCE_CAP_M

    def test_validation(self) -> None:
        with pytest.raises(ValueError, match="side"):
            lateral_clearance(self.fab, (0.0, 0.0), 0.0, 0.0, 1.0, 0.0, 0)
        with pytest.raises(ValueError, match="s_from_m"):
            lateral_clearance(self.fab, (0.0, 0.0), 0.0, 2.0, 1.0, 0.0, 1)
        with pytest.raises(ValueError, match="path_dir_rad"):
            lateral_clearance(self.fab, (0.0, 0.0), float("nan"), 0.0, 1.0, 0.0, 1)


# --------------------------------------------------------------------------- the paper's floor

ROUTE = [(0.0, 0.0), (50.0, 50.0), (90.0, 0.0), (150.0, 1.0)]
PAPER_CLEARANCE = [  # (left, right) [m] per leg
    (4.0, 1.5),  # leg 1: bypass on the left
    (1.1, 1.1),  # leg 2: narrow aisle, wait
    (1.1, 4.0),  # leg 3: bypass on the right
]


@pytest.mark.parametrize("leg", [0, 1, 2])
def test_paper_map_corridors(leg: int) -> None:
    fab = load_map("paper")
    (ax, ay), (bx, by) = ROUTE[leg], ROUTE[leg + 1]
    heading = math.atan2(by - ay, bx - ax)
    length = math.hypot(bx - ax, by - ay)
    left, right = PAPER_CLEARANCE[leg]
    for s in np.linspace(6.0, length - 6.0, 7):
        for e_from, half_window in ((0.0, 1.0), (0.3, 2.0)):
            window = (ax, ay), heading, s - half_window, s + half_window, e_from
            assert lateral_clearance(fab, *window, 1) == pytest.approx(left - e_from, abs=1e-4)
            assert lateral_clearance(fab, *window, -1) == pytest.approx(right + e_from, abs=1e-4)


def test_paper_route_is_free_and_the_corners_open() -> None:
    fab = load_map("paper")
    n = len(fab.fixtures)
    for leg in range(3):
        a, b = np.array(ROUTE[leg]), np.array(ROUTE[leg + 1])
        assert fab.segment_is_free(a, b, 0.5)
        assert fab.rects.segment_distances(a, b)[:n].min() >= 1.0
    for x, y in ROUTE:
        assert fab.rects.distance(np.array([[x, y]]))[0] >= 3.0  # open round each waypoint
