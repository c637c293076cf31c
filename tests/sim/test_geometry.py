"""Ray casting, culling and distances on packed rectangles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.geometry import RectSet, rect_row
from sim.types import Rect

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


def test_rows_pack_the_same_bits_as_from_rects_and_merged() -> None:
    """`rect_row` and `RectSet.from_rows` give the arrays of `from_rects` and `merged`, to
    the bit, and so the same casts; `rows` gives a set's rows back."""
    rng = np.random.default_rng(11)
    for _ in range(300):
        base = RectSet.from_rects(random_scene(rng, int(rng.integers(0, 6))))
        rects = random_scene(rng, int(rng.integers(0, 30)))
        rects += [Rect(float(v), 0.0, 0.8, 0.55, float(v)) for v in rng.uniform(-1e3, 1e3, 2)]
        want = base.merged(RectSet.from_rects(rects))
        got = RectSet.from_rows(base.rows() + b"".join(rect_row(r) for r in rects))
        for name in ("centers", "radius", "axes", "slabs"):
            a, b = getattr(got, name), getattr(want, name)
            assert a.shape == b.shape and a.tobytes() == b.tobytes(), name
        assert not got.slabs.flags.writeable
        origins = rng.uniform(-10, 10, (40, 2))
        heading = rng.uniform(-math.pi, math.pi, 40)
        d = np.stack((np.cos(heading), np.sin(heading)), axis=1)
        assert got.cast(origins, d, 6.0).tobytes() == want.cast(origins, d, 6.0).tobytes()
    assert RectSet.from_rows(b"").cast(np.zeros((1, 2)), np.array([[1.0, 0.0]]), 6.0) == 6.0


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
