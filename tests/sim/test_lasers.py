"""The corner lasers, unexplained hits and the free space beside the path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.fabmap import FabMap, load_map, map_from_dict
from sim.geometry import RectSet
from sim.lasers import CLEARANCE_CAP_M, LaserRig, lateral_clearance, unexplained_hits
from sim.types import Pose, Rect
from tests.sim.test_fabmap import small_map

SQRT2 = math.sqrt(2.0)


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


def test_rig_ranges_are_the_sweep_of_scan_without_its_points() -> None:
    fab = load_map("paper")
    world = fab.rects.merged(RectSet.from_rects([Rect(3.0, 1.0, 1.0, 0.6, 0.4, "obstacle")]))
    rig = LaserRig(beams_per_scanner=28)
    for x, y, theta in ((1.0, 0.5, 0.2), (20.0, 18.0, -2.9), (0.0, 0.0, 0.0)):
        scan = rig.scan(Pose(x, y, theta), world, np.random.default_rng(5))
        origins_h, directions_t, ranges, hit = rig.ranges(
            x, y, theta, world, np.random.default_rng(5)
        )
        np.testing.assert_array_equal(ranges, scan.ranges_m)  # the same noise, bit for bit
        np.testing.assert_array_equal(hit, scan.hit)
        np.testing.assert_array_equal(origins_h[:2].T, scan.origins)
        np.testing.assert_array_equal(directions_t.T, scan.directions)
        assert hit.any()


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
