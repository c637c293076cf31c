"""The lasers' scene: the map near packed once per metre, the robots' footprints added per
scan; every sweep equal, to the bit, to one cast against the map near and every obstacle
alive packed from its `Rect` and merged at every change (the reference kept here)."""

from __future__ import annotations

import dataclasses
import math
import pickle
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from sim.fabmap import FabMap, load_map
from sim.geometry import RectSet
from sim.lasers import LaserRig, unexplained_hits
from sim.params import SimConfig
from sim.scene import Footprint, LaserScene, packed
from sim.sensors import CULL_SLACK_M, Hits, Sensors
from sim.shared import RobotState, SharedWorld
from sim.types import Obstacle, Pose, Rect

CONFIG = SimConfig()
VIEW_M = CONFIG.sensors.laser_range_m + 2.0  # [m] the workers' view radius
HALF_DIAG_M = math.hypot(CONFIG.robot.length_m, CONFIG.robot.width_m) / 2
REACH_M = CONFIG.sensors.laser_range_m + HALF_DIAG_M  # [m] of a beam from the centre


class _Reference:
    """The scan as it was cast before the scene was packed once (`Sensors.scan` and
    `Sensors.scene` of ace59b6, line for line): the map near, culled once per metre, then
    every obstacle alive packed from its `Rect` and merged, whenever anything moved."""

    def __init__(self, config: SimConfig, fab_map: FabMap, seed: int) -> None:
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._map_rects = fab_map.rects
        c = config
        self._rig = LaserRig(
            chassis_length_m=c.robot.length_m,
            chassis_width_m=c.robot.width_m,
            beams_per_scanner=c.sensors.laser_beams,
            max_range_m=c.sensors.laser_range_m,
            range_sigma_m=c.sensors.laser_sigma_m,
        )
        self._beam_step_rad = self._rig.fov_rad / max(c.sensors.laser_beams - 1, 1)
        self._scene_key: tuple[object, ...] | None = None
        self._scene: RectSet = self._map_rects
        self._near_map: RectSet = self._map_rects
        self._cull_xy = (math.inf, math.inf)

    def scan(
        self,
        x: Sequence[float],
        est: Sequence[float],
        obstacles: Sequence[Obstacle],
        mission_id: str | None,
        world_t_s: float,
    ) -> Hits:
        scene, alive = self.scene(x, obstacles, mission_id, world_t_s)
        scan = self._rig.scan(Pose(x[0], x[1], x[2]), scene, self._rng)
        c, s = math.cos(est[2]), math.sin(est[2])
        rot_t = np.array([[c, s], [-s, c]])
        origins = self._rig.origins_robot @ rot_t + (est[0], est[1])
        points = origins + scan.ranges_m[:, None] * (self._rig.directions_robot @ rot_t)
        scan = dataclasses.replace(scan, origins=origins, points=points)
        mask = unexplained_hits(scan, self._near_map, self.config.nav.map_tol_m)
        return Hits(scan.points[mask], scan.ranges_m[mask] * self._beam_step_rad, alive)

    def scene(
        self,
        x: Sequence[float],
        obstacles: Sequence[Obstacle],
        mission_id: str | None,
        world_t_s: float,
    ) -> tuple[RectSet, tuple[Obstacle, ...]]:
        alive = [o for o in obstacles if o.alive(world_t_s) and o.seen_by(mission_id)]
        key = tuple(
            (o.id, o.rect.cx, o.rect.cy, o.rect.yaw) if o.rect.kind == "robot" else o.id
            for o in alive
        )
        moved = math.hypot(x[0] - self._cull_xy[0], x[1] - self._cull_xy[1])
        if moved > CULL_SLACK_M:
            r = self.config.robot
            reach = self.config.sensors.laser_range_m + math.hypot(r.length_m, r.width_m) / 2
            self._near_map = self._map_rects.near(x[0], x[1], reach + CULL_SLACK_M)
            self._cull_xy = (x[0], x[1])
            self._scene_key = None
        if key != self._scene_key:
            near_map = self._near_map
            self._scene = (
                near_map.merged(RectSet.from_rects([o.rect for o in alive])) if alive else near_map
            )
            self._scene_key = key
        return self._scene, tuple(alive)


def _same_hits(got: Hits, want: Hits) -> None:
    assert got.points.shape == want.points.shape
    assert got.points.tobytes() == want.points.tobytes()
    assert got.gaps_m.tobytes() == want.gaps_m.tobytes()
    assert len(got.sources) == len(want.sources)
    assert all(a is b for a, b in zip(got.sources, want.sources, strict=True))


def _same_sweeps(pose: Pose, got: RectSet, want: RectSet) -> None:
    """The exact sweeps (no noise) against both scenes: ranges, hits and points."""
    rig = LaserRig(
        chassis_length_m=CONFIG.robot.length_m,
        chassis_width_m=CONFIG.robot.width_m,
        beams_per_scanner=CONFIG.sensors.laser_beams,
        max_range_m=CONFIG.sensors.laser_range_m,
    )
    a, b = rig.scan(pose, got, None), rig.scan(pose, want, None)
    for name in ("ranges_m", "hit", "points", "origins", "directions"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


def _placed(
    rng: np.random.Generator, me: tuple[float, float, float], fab: FabMap, kind: int
) -> Pose:
    """Another robot's pose near `me`, of a case that decides a scene (`kind` 0 to 6)."""
    x, y, theta = me
    if kind == 0:  # anywhere in view
        d, a = float(rng.uniform(0.6, VIEW_M)), float(rng.uniform(-math.pi, math.pi))
        return Pose(x + d * math.cos(a), y + d * math.sin(a), float(rng.uniform(-4, 4)))
    if kind == 1:  # on the edge or corner of a cell of the view grid
        i, j = (float(VIEW_M * rng.integers(-30, 30)) for _ in range(2))
        eps = float(rng.choice([0.0, 1e-12, -1e-12]))
        px = i + eps if rng.random() < 0.5 else x + float(rng.uniform(-VIEW_M, VIEW_M))
        return Pose(px, j if rng.random() < 0.5 else y + eps, float(rng.uniform(-4, 4)))
    if kind == 2:  # its bounding circle at the scene's reach, a hair inside or out
        a = float(rng.uniform(-math.pi, math.pi))
        d = REACH_M + HALF_DIAG_M + float(rng.choice([0.0, 1e-9, -1e-9, 1e-3, -1e-3]))
        return Pose(x + d * math.cos(a), y + d * math.sin(a), float(rng.uniform(-4, 4)))
    if kind == 3:  # its near side square to a beam, at the laser range or a hair off it
        rig = LaserRig(CONFIG.robot.length_m, CONFIG.robot.width_m, CONFIG.sensors.laser_beams)
        k = int(rng.integers(rig.n_beams))
        c, s = math.cos(theta), math.sin(theta)
        ox, oy = rig.origins_robot[k]
        dx, dy = rig.directions_robot[k]
        ox, oy = x + c * ox - s * oy, y + s * ox + c * oy
        dx, dy = c * dx - s * dy, s * dx + c * dy
        along = CONFIG.sensors.laser_range_m + float(rng.choice([0.0, 1e-12, -1e-12, 1e-6]))
        along += CONFIG.robot.length_m / 2
        return Pose(ox + along * dx, oy + along * dy, math.atan2(dy, dx))
    if kind == 4:  # on or across a fixture of the map
        f = fab.fixtures[int(rng.integers(len(fab.fixtures)))] if fab.fixtures else None
        if f is None:
            return Pose(x + 3.0, y, 0.0)
        u = float(rng.uniform(-0.6, 0.6)) * f.length_m
        return Pose(f.cx + u * math.cos(f.yaw), f.cy + u * math.sin(f.yaw), f.yaw)
    if kind == 5:  # touching me, or overlapping me
        d = float(rng.uniform(0.0, 1.2))
        a = float(rng.uniform(-math.pi, math.pi))
        return Pose(x + d * math.cos(a), y + d * math.sin(a), float(rng.uniform(-4, 4)))
    # in view but out of the lasers' reach
    d = float(rng.uniform(REACH_M + HALF_DIAG_M + 1e-3, VIEW_M))
    a = float(rng.uniform(-math.pi, math.pi))
    return Pose(x + d * math.cos(a), y + d * math.sin(a), float(rng.uniform(-4, 4)))


def _standing(rng: np.random.Generator, me: tuple[float, float, float]) -> list[Obstacle]:
    """People and carts about: some alive, some gone or to come, some only for another
    mission; and a robot-kind obstacle that is not a world footprint."""
    x, y, _ = me
    out = []
    for i in range(int(rng.integers(0, 5))):
        d = float(rng.uniform(0.5, 12.0))
        a = float(rng.uniform(-math.pi, math.pi))
        rect = Rect(x + d * math.cos(a), y + d * math.sin(a), 0.8, 0.6, a, "obstacle", f"o{i}")
        appeared = float(rng.choice([0.0, 0.5, 50.0]))
        lifetime = None if rng.random() < 0.5 else float(rng.uniform(0.1, 30.0))
        owner = None if rng.random() < 0.6 else str(rng.choice(["mine", "theirs"]))
        out.append(Obstacle(f"obs-{i}", rect, appeared, lifetime, owner))
    if rng.random() < 0.3:
        rect = Rect(x + 2.0, y - 1.0, 0.8, 0.55, 0.4, "robot", "visitor")
        out.append(Obstacle("robot:visitor", rect, 0.0))
    return out


@pytest.mark.parametrize(("map_name", "seed"), [("paper", s) for s in range(5)] + [("open", 9)])
def test_each_scan_equals_the_scan_against_every_obstacle_merged(map_name: str, seed: int) -> None:
    """A robot drives through random scenes (others at cell edges, at exactly the laser
    range, at the scene's reach, on fixtures, out of reach, none at all), its lasers
    noisy: every scan's hits, gaps and sources equal the reference's, bit for bit, and
    the exact sweeps against both scenes give the same ranges, hits and points."""
    rng = np.random.default_rng(seed)
    fab = load_map(map_name)
    sensors, reference = Sensors(CONFIG, fab, seed), _Reference(CONFIG, fab, seed)
    world = SharedWorld(CONFIG.robot, VIEW_M)
    x, y, theta = 40.0, 30.0, 0.3
    if map_name == "paper":
        x, y = (float(v) for v in fab.fixtures[0].corners()[0])
    empty = within = 0
    for k in range(120):
        x += float(rng.normal(0.0, 0.4))
        y += float(rng.normal(0.0, 0.4))
        theta += float(rng.normal(0.0, 0.3))
        if k % 7 == 0:  # now and then on a cell's edge itself
            x = VIEW_M * round(x / VIEW_M)
        me = (x, y, theta)
        world.update(RobotState("me", x, y, theta, 1.0, 0.1 * k))
        n = 0 if k % 10 == 3 else int(rng.integers(1, 25))
        out_of_reach = k % 10 == 6
        for i in range(n):
            p = _placed(rng, me, fab, 6 if out_of_reach else int(rng.integers(7)))
            world.update(RobotState(f"r{i}", p.x, p.y, p.theta, 1.0, 0.1 * k))
        for i in range(n, 25):
            world.remove(f"r{i}")
        obstacles = [*_standing(rng, me), *world.view("me")] if k % 4 else world.view("me")
        est = (x + float(rng.normal(0, 0.01)), y + float(rng.normal(0, 0.01)), theta + 0.002)
        state = (x, y, theta, 0.0, 0.0, 0.0)
        got = sensors.scan(state, est, obstacles, "mine", 1.0)
        want = reference.scan(state, est, obstacles, "mine", 1.0)
        _same_hits(got, want)
        scene, _ = sensors.scene(state, obstacles, "mine", 1.0)
        old, _ = reference.scene(state, obstacles, "mine", 1.0)
        _same_sweeps(Pose(x, y, theta), scene, old)
        robots = sum(1 for o in got.sources if o.rect.kind == "robot")
        empty += robots > 0 and len(scene) == len(sensors._scene.static)
        within += len(scene) > len(sensors._scene.static)
    assert empty > 5 and within > 50  # both kinds of scan were met


def test_a_footprint_out_of_reach_is_not_cast_and_one_at_the_reach_is() -> None:
    fab = load_map("open")
    sensors = Sensors(CONFIG, fab, 0)
    x = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def robot_at(d: float) -> Footprint:
        return Footprint("robot:b", Rect(d, 0.0, 0.8, 0.55, 0.0, "robot"), 0.0)

    near, _ = sensors.scene(x, [], None, 0.0)
    beyond = REACH_M + HALF_DIAG_M + 0.01
    scene, alive = sensors.scene(x, [robot_at(beyond)], None, 0.0)
    assert scene is near and len(alive) == 1  # left out, but still a source of the scan
    scene, _ = sensors.scene(x, [robot_at(REACH_M + HALF_DIAG_M)], None, 0.0)
    assert len(scene) == len(near) + 1
    far = robot_at(CONFIG.sensors.laser_range_m + CONFIG.robot.length_m)  # its side at 6 m
    scene, _ = sensors.scene(x, [far], None, 0.0)
    assert len(scene) == len(near) + 1
    nan = Footprint("robot:c", Rect(math.nan, 0.0, 0.8, 0.55, 0.0, "robot"), 0.0)
    assert sensors.scene(x, [nan], None, 0.0)[0] is near


def test_the_scene_is_kept_while_nothing_in_it_moves_and_packed_again_when_it_does() -> None:
    fab = load_map("paper")
    sensors = Sensors(CONFIG, fab, 0)
    x = (60.0, 20.0, 0.3, 0.0, 0.0, 0.0)
    b = Footprint("robot:b", Rect(62.0, 20.0, 0.8, 0.55, 0.0, "robot"), 0.0)
    cart = Obstacle("cart", Rect(58.0, 21.0, 1.0, 0.6, 0.0, "obstacle"), 0.0)
    first, _ = sensors.scene(x, [b, cart], None, 0.0)
    again = Footprint("robot:b", Rect(62.0, 20.0, 0.8, 0.55, 0.0, "robot"), 0.0)
    assert sensors.scene(x, [again, cart], None, 0.0)[0] is first  # the same place
    moved = Footprint("robot:b", Rect(62.5, 20.0, 0.8, 0.55, 0.0, "robot"), 0.0)
    second, _ = sensors.scene(x, [moved, cart], None, 0.0)
    assert second is not first
    assert second.centers.tolist()[-1] == [62.5, 20.0]
    gone, _ = sensors.scene(x, [moved], None, 0.0)  # the cart left: the static part anew
    assert len(gone) == len(second) - 1


def test_a_footprint_is_packed_once_and_keeps_the_obstacle_s_equality_and_pickle() -> None:
    rect = Rect(1.0, 2.0, 0.8, 0.55, 0.7, "robot", "b")
    fp = Footprint("robot:b", rect, 0.0)
    assert fp.packed() is fp.packed()
    twin = Footprint("robot:b", rect, 0.0)
    assert fp == twin and hash(fp) == hash(twin)
    assert isinstance(fp, Obstacle) and fp.alive(3.0) and fp.seen_by("any")
    back: Any = pickle.loads(pickle.dumps(fp))
    assert back == fp and back.packed() == fp.packed()
    fresh: Any = pickle.loads(pickle.dumps(Footprint("robot:b", rect, 0.0)))  # never packed
    assert fresh.packed() == packed(rect)
    one = RectSet.from_rows(fp.packed()[3])
    want = RectSet.from_rects([rect])
    for name in ("centers", "radius", "axes", "slabs"):
        assert getattr(one, name).tobytes() == getattr(want, name).tobytes()


def test_the_scene_alone_culls_the_map_once_per_metre() -> None:
    fab = load_map("paper")
    scene = LaserScene(fab.rects, REACH_M, CULL_SLACK_M)
    scene.at(60.0, 20.0, ())
    near = scene.near_map
    assert len(near) < len(fab.rects)
    scene.at(60.5, 20.5, ())
    assert scene.near_map is near  # under a metre away
    scene.at(61.0, 21.0, ())
    assert scene.near_map is not near
