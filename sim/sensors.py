"""What the robot measures: its pose (y = C X + w) every period, and the corner lasers' hits."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim import model
from sim.fabmap import FabMap
from sim.geometry import FloatArray, RectSet
from sim.lasers import LaserRig, unexplained
from sim.params import SimConfig
from sim.scene import LaserScene
from sim.types import Obstacle

NOISE_BLOCK = 512  # sensor noise is drawn this many periods at a time
CULL_SLACK_M = 1.0  # [m] the lasers' scene is re-culled after this much travel


@dataclass(frozen=True, eq=False)
class Hits:
    """The hits of one laser scan that the map does not explain, M of them, placed from
    where the robot believes it is (its estimate), as a real robot places them."""

    points: FloatArray
    """(M, 2) hit points, world frame [m]."""
    gaps_m: FloatArray
    """(M,) gap to the next beam of the same scanner at the hit's range [m]: how far an
    edge may lie beyond the outermost hit on it."""
    sources: tuple[Obstacle, ...] = ()
    """The world's obstacles in the scene of this scan (other robots among them): the
    world knows what stands where, which tells a robot from a person."""

    def source_at(self, x: float, y: float, margin_m: float) -> Obstacle | None:
        """The obstacle of the scene standing at (x, y) [m], its rectangle grown by
        `margin_m`; the nearest centre when several do; None when none does."""
        best: Obstacle | None = None
        best_d = math.inf
        for o in self.sources:
            if o.rect.contains(x, y, margin_m):
                d = math.hypot(o.rect.cx - x, o.rect.cy - y)
                if d < best_d:
                    best, best_d = o, d
        return best

    def in_frame(
        self, ox: float, oy: float, ux: float, uy: float
    ) -> tuple[FloatArray, FloatArray] | None:
        """The points in the frame with origin (ox, oy) and unit x axis (ux, uy): (along,
        to the left), each (M,) [m]; None when there are none."""
        if not len(self.points):
            return None
        pts = self.points
        dx, dy = pts[:, 0] - ox, pts[:, 1] - oy
        return ux * dx + uy * dy, -uy * dx + ux * dy


class Sensors:
    """The positioning system and gyroscope (Gaussian noise on x, y, θ) and the four corner
    lasers, cast from the true pose against the map and the obstacles of the moment.

    One random generator feeds both, in the order they are used, so that a run is
    reproduced exactly from its seed and from a checkpoint.
    """

    def __init__(self, config: SimConfig, fab_map: FabMap, seed: int) -> None:
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._noise: list[list[float]] = []
        self._noise_state: Mapping[str, Any] | None = None
        self._noise_i = 0
        self.attach(fab_map)

    def attach(self, fab_map: FabMap) -> None:
        """Use `fab_map` (again, after a restore: it is not part of the saved state)."""
        c = self.config
        self._map_rects: RectSet = fab_map.rects
        self._rig = LaserRig(
            chassis_length_m=c.robot.length_m,
            chassis_width_m=c.robot.width_m,
            beams_per_scanner=c.sensors.laser_beams,
            max_range_m=c.sensors.laser_range_m,
            range_sigma_m=c.sensors.laser_sigma_m,
        )
        self._beam_step_rad = self._rig.fov_rad / max(c.sensors.laser_beams - 1, 1)
        # Only what the lasers can reach matters: the beams' range from the corners.
        reach = c.sensors.laser_range_m + math.hypot(c.robot.length_m, c.robot.width_m) / 2
        self._scene = LaserScene(self._map_rects, reach, CULL_SLACK_M)

    def __getstate__(self) -> dict[str, Any]:
        # The noise block is more than half the size: redrawn from `_noise_state` instead.
        return {k: self.__dict__[k] for k in ("config", "_rng", "_noise_state", "_noise_i")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._noise = []
        if self._noise_state is not None:
            again = np.random.default_rng()
            again.bit_generator.state = self._noise_state
            self._noise = again.standard_normal((NOISE_BLOCK, 3)).tolist()

    def measure(self, x: model.State) -> tuple[float, float, float]:
        """y = C X + w: the measured (x [m], y [m], θ [rad]) of the true state `x`."""
        n = self._next_noise()
        s = self.config.sensors
        return (
            x[0] + n[0] * s.sigma_xy_m,
            x[1] + n[1] * s.sigma_xy_m,
            x[2] + n[2] * s.sigma_theta_rad,
        )

    def scan(
        self,
        x: model.State,
        est: Sequence[float],
        obstacles: Sequence[Obstacle],
        mission_id: str | None,
        world_t_s: float,
    ) -> Hits:
        """One sweep from the true state `x` against the map and the `obstacles` alive at
        `world_t_s` that this mission meets; the hits are placed from the estimate `est`."""
        scene, alive = self.scene(x, obstacles, mission_id, world_t_s)
        # The beams travel from the true pose; the robot places what they hit from where
        # it believes it is (its estimate), as a real robot does.
        rig = self._rig
        _, _, ranges, hit = rig.ranges(x[0], x[1], x[2], scene, self._rng)
        c, s = math.cos(est[2]), math.sin(est[2])
        rot_t = np.array([[c, s], [-s, c]])
        origins = rig.origins_robot @ rot_t + (est[0], est[1])
        points = origins + ranges[:, None] * (rig.directions_robot @ rot_t)
        mask = unexplained(points, hit, self._scene.near_map, self.config.nav.map_tol_m)
        return Hits(points[mask], ranges[mask] * self._beam_step_rad, alive)

    def scene(
        self,
        x: Sequence[float],
        obstacles: Sequence[Obstacle],
        mission_id: str | None,
        world_t_s: float,
    ) -> tuple[RectSet, tuple[Obstacle, ...]]:
        """What a sweep from the true position (`x[0]`, `x[1]`) [m] is cast against: the
        map's rectangles within the lasers' reach (culled once per `CULL_SLACK_M` of
        travel) and those of the `obstacles` alive at `world_t_s` that this mission meets
        (`sim.scene.LaserScene`: the other robots' footprints added per scan, only those
        within reach); and those obstacles, in their order."""
        alive = tuple([o for o in obstacles if o.alive(world_t_s) and o.seen_by(mission_id)])
        return self._scene.at(x[0], x[1], alive), alive

    def _next_noise(self) -> list[float]:
        """Three standard normal draws (x, y, θ sensors), from a block drawn 512 at a time."""
        if self._noise_i >= len(self._noise):
            self._noise = self.draw_noise_block().tolist()
            self._noise_i = 0
        row: list[float] = self._noise[self._noise_i]
        self._noise_i += 1
        return row

    def draw_noise_block(self) -> FloatArray:
        """The next block of pose noise, (`NOISE_BLOCK`, 3) standard normal draws, from this
        robot's generator (where `measure` takes them when its block is used up; the
        batched path, `sim.batch`, draws its own blocks here, in the same order)."""
        self._noise_state = self._rng.bit_generator.state  # to redraw it on restore
        return self._rng.standard_normal((NOISE_BLOCK, 3))

    def noise_block(self) -> tuple[list[list[float]], int]:
        """The pose noise block in use and the index of its next row (`len` of the block
        when the next `measure` draws a new one)."""
        return self._noise, self._noise_i

    def set_noise_block(self, block: list[list[float]], index: int) -> None:
        """Take over a noise block and the index of its next row: what `sim.batch` used
        while it measured for this robot (drawn by `draw_noise_block`)."""
        self._noise, self._noise_i = block, index
