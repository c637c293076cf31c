"""The robots' paths and trails in the dashboard's 3D scene: a path drawn anew when its
version changes, a trail in chunks of TRAIL_CHUNK points of which only the last is sent
again."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import viser

from web import geometry
from web.state import FleetState
from web.style import STATUS_RGB

PATH_RGB = (71, 85, 105)
TRAIL_CHUNK = 400  # trail points per line-segment node; full chunks are never resent


@dataclass(slots=True)
class _TrailNodes:
    mission_id: str | None = None
    version: int = -1
    points: int = 0  # trail points drawn
    chunks: list[viser.LineSegmentsHandle] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class _TrailUpdate:
    """What changed in a robot's trail: points from index `first` on, of `n` in all."""

    robot_id: str
    mission_id: str | None
    version: int
    restart: bool  # a new mission or a thinned trail: draw it anew
    first: int
    n: int
    xs: np.ndarray  # [m] shape (n - first,)
    ys: np.ndarray  # [m] shape (n - first,)
    rgbs: list[tuple[int, int, int]]


class Trails:
    """Draws the paths and trails of `state`'s robots (render thread only)."""

    def __init__(self, state: FleetState) -> None:
        self.state = state
        self._paths: dict[str, tuple[int, viser.LineSegmentsHandle | None]] = {}
        self._trails: dict[str, _TrailNodes] = {}

    def draw(self, server: viser.ViserServer) -> None:
        """The paths whose version changed, and what each trail gained since the last call."""
        paths = []
        trails = []
        with self.state.lock:
            for robot_id, r in self.state.robots.items():
                if self._paths.get(robot_id, (-1, None))[0] != r.path_version:
                    paths.append((robot_id, r.path_version, r.path_xy.copy()))
                nodes = self._trails.setdefault(robot_id, _TrailNodes())
                if nodes.version == r.trail_version:
                    continue
                n = len(r.trail_x)
                restart = nodes.mission_id != r.mission_id or n < nodes.points
                # Copy only what is not drawn yet: from the start of the last chunk on.
                first = 0 if restart else max(0, len(nodes.chunks) - 1) * TRAIL_CHUNK
                trails.append(
                    _TrailUpdate(
                        robot_id, r.mission_id, r.trail_version, restart, first, n,
                        np.array(r.trail_x[first:]), np.array(r.trail_y[first:]),
                        [STATUS_RGB[st] for st in r.trail_status[first:]],
                    )
                )  # fmt: skip
        for robot_id, version, path_xy in paths:
            self._draw_path(server, robot_id, version, path_xy)
        for trail in trails:
            self._draw_trail(server, trail)

    def _draw_path(
        self, server: viser.ViserServer, robot_id: str, version: int, path_xy: np.ndarray
    ) -> None:
        _, old = self._paths.get(robot_id, (-1, None))
        if old is not None:
            old.remove()
        handle = None
        if len(path_xy) >= 2:
            z = 0.015
            legs = np.stack(
                [np.c_[path_xy[:-1], np.full(len(path_xy) - 1, z)],
                 np.c_[path_xy[1:], np.full(len(path_xy) - 1, z)]], axis=1,
            )  # fmt: skip
            posts = np.stack(
                [np.c_[path_xy[1:], np.zeros(len(path_xy) - 1)],
                 np.c_[path_xy[1:], np.full(len(path_xy) - 1, 0.6)]], axis=1,
            )  # fmt: skip
            handle = server.scene.add_line_segments(
                f"/paths/{robot_id}",
                np.concatenate([legs, posts]),
                PATH_RGB,
                thickness=0.04,
            )
        self._paths[robot_id] = (version, handle)

    def _draw_trail(self, server: viser.ViserServer, trail: _TrailUpdate) -> None:
        """Chunk k holds trail points [k * TRAIL_CHUNK, (k + 1) * TRAIL_CHUNK]; a full chunk is
        never sent again, the last one is updated in place (cheaper than a new node)."""
        nodes = self._trails[trail.robot_id]
        if trail.restart:
            for chunk in nodes.chunks:
                chunk.remove()
            nodes.chunks = []
        first, n = trail.first, trail.n
        nodes.mission_id, nodes.version, nodes.points = trail.mission_id, trail.version, n
        if n < 2:
            return
        rgb = np.asarray(trail.rgbs, dtype=np.uint8)
        z = np.full(len(trail.xs), 0.03)
        pts = np.stack([trail.xs, trail.ys, z], axis=1)
        for k in range(first // TRAIL_CHUNK, (n - 2) // TRAIL_CHUNK + 1):
            lo, hi = k * TRAIL_CHUNK - first, min(n - 1, (k + 1) * TRAIL_CHUNK) - first
            segments = np.stack([pts[lo:hi], pts[lo + 1 : hi + 1]], axis=1).astype(np.float32)
            seg_rgb = rgb[lo + 1 : hi + 1]
            colors = np.stack([seg_rgb, seg_rgb], axis=1)
            if k < len(nodes.chunks):
                chunk = nodes.chunks[k]
                chunk.points = segments
                chunk.colors = colors
            else:
                nodes.chunks.append(
                    server.scene.add_line_segments(
                        f"/trails/{geometry.safe_name(trail.robot_id)}/{k}",
                        segments,
                        colors,
                        thickness=0.07,
                    )
                )
