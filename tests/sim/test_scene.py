"""The lasers' scene: the map within their reach, then the obstacles of the moment."""

from __future__ import annotations

import numpy as np

from sim.fabmap import load_map
from sim.geometry import RectSet
from sim.params import SimConfig
from sim.sensors import Sensors
from sim.types import Obstacle, Rect


def _packed_field_by_field(rects: list[Rect]) -> RectSet:
    """The rectangles packed an array per field, as `RectSet.from_rects` is written."""
    centers = np.array([(r.cx, r.cy) for r in rects], dtype=float).reshape(-1, 2)
    yaw = np.array([r.yaw for r in rects], dtype=float)
    half = np.array([(r.length_m / 2, r.width_m / 2) for r in rects], dtype=float)
    return RectSet.from_arrays(centers, np.cos(yaw), np.sin(yaw), half.reshape(-1, 2))


def _random_rects(rng: np.random.Generator, n: int) -> list[Rect]:
    return [
        Rect(
            float(rng.uniform(-100, 100)),
            float(rng.uniform(-100, 100)),
            float(rng.uniform(0.1, 5.0)),
            float(rng.uniform(0.1, 5.0)),
            float(rng.uniform(-10.0, 10.0)),
            "robot" if rng.random() < 0.5 else "obstacle",
            f"o{i}",
        )
        for i in range(n)
    ]


def test_the_scene_is_the_map_near_then_the_obstacles_alive_in_order() -> None:
    config = SimConfig()
    fab_map = load_map("paper")
    sensors = Sensors(config, fab_map, 0)
    rng = np.random.default_rng(5)
    rects = _random_rects(rng, 12)
    obstacles = [
        Obstacle(f"robot:{r.name}" if r.kind == "robot" else r.name, r, 1.0 * (i % 3), None)
        for i, r in enumerate(rects)
    ]
    obstacles.append(Obstacle("someone else's", rects[0], 0.0, None, "other mission"))
    x = (60.0, 20.0, 0.3, 0.0, 0.0, 0.0)
    scene, alive = sensors.scene(x, obstacles, "mine", 1.5)
    assert [o.id for o in alive] == [o.id for i, o in enumerate(obstacles[:12]) if i % 3 < 2]
    near = fab_map.rects.near(60.0, 20.0, 6.0 + np.hypot(0.8, 0.55) / 2 + 1.0)
    want = near.merged(_packed_field_by_field([o.rect for o in alive]))
    assert scene.slabs.tobytes() == want.slabs.tobytes()
    assert scene.axes.tobytes() == want.axes.tobytes()
    assert scene.radius.tobytes() == want.radius.tobytes()
    again, _ = sensors.scene(x, obstacles, "mine", 1.5)
    assert again is scene  # nothing near changed: not packed again
