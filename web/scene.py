"""The dashboard's 3D scene: the fab floor, the robots, the obstacles, the traffic's lines;
their paths and trails (web/trails.py)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import viser

from service.schemas import ObstaclePublic
from web import geometry
from web.labels import Anchor, LabelItem, Marker, Overview, declutter
from web.state import FleetState
from web.style import (
    LINE_STATUS_RGB,
    LINE_STATUS_TABLE,
    STATUS_INDEX,
    STATUS_RGB,
    STATUS_TABLE,
    linear_rgb,
)
from web.track import Status
from web.trails import Trails

FIXTURE_HEIGHT_M = {"wall": 1.2, "equipment": 1.0}  # low enough to see robots behind them
FIXTURE_RGB = {"wall": (132, 140, 152), "equipment": (190, 202, 218)}
OBSTACLE_RGB = (249, 115, 22)
YIELD_RGB = (168, 85, 247)  # who waits for whom, and the stretch it keeps clear
RESERVED_RGB = (20, 184, 166)  # the stretch ahead a robot holds
RESERVED_SNAP_M = 0.5  # [m] the line from a robot is drawn anew once it moved this far
OBSTACLE_HEIGHT_M = 1.1
PIN_BOTTOM_M = 0.62  # [m] the marker's dot, just above the robot's load
PIN_TOP_M = 3.4  # [m] the top of the marker's pin, where the robot's label sits: high enough
# that at the overview camera the label clears the dot below it
DOT_PX = 12.0  # [px] the marker's dot: a constant size on screen, however far the camera
PIN_PX = 3.0  # [px] the pin's thickness
DOT_SPAN_M = 0.02  # [m] the dot is a segment this short: its round caps make it a disc
ROBOT_LABEL_SCALE = 0.95  # font_screen_scale of a robot's label
OBSTACLE_LABEL_SCALE = 0.8  # of an obstacle's
LABEL_STEP_M = 0.05  # [m] a label moves once its robot moved this far
LABEL_BUDGET_INVERSE = 20.0  # label passes take at most 1/20 of the render thread's time


@dataclass(frozen=True, slots=True)
class _Shown:
    """A robot as the scene draws it, copied under the state's lock."""

    robot_id: str
    pose_version: int
    x: float  # [m]
    y: float  # [m]
    theta: float  # [rad]
    status: Status


@dataclass(slots=True)
class _Label:
    """A label as drawn."""

    handle: viser.LabelHandle
    text: str
    xyz: tuple[float, float, float]  # [m]
    anchor: Anchor
    font_scale: float


@dataclass
class FloorLines:
    """One scene node of line segments just above the floor, drawn anew only when its
    segments change."""

    name: str
    z: float  # [m] above the floor
    rgb: tuple[int, int, int]
    thickness_px: float
    node: viser.LineSegmentsHandle | None = None
    drawn: list[tuple[float, ...]] = field(default_factory=list)

    def draw(self, server: viser.ViserServer, segments: list[tuple[float, ...]]) -> None:
        """(x0, y0, x1, y1) per segment [m]; none: the node goes."""
        if segments == self.drawn:
            return
        self.drawn = segments
        if self.node is not None:
            self.node.remove()
            self.node = None
        if segments:
            z = self.z
            points = np.array([[(a, b, z), (c, d, z)] for a, b, c, d in segments], dtype=float)
            self.node = server.scene.add_line_segments(
                self.name,
                points,
                linear_rgb(self.rgb),
                thickness=self.thickness_px,
                thickness_units="screen",
            )


class Scene:
    """Draws `state` into a viser scene; each method redraws only what changed since its last
    call (render thread only)."""

    def __init__(self, state: FleetState, label_hz: float) -> None:
        self.state = state
        self.label_hz = label_hz  # [Hz] robot id labels move at most this often
        self._map_drawn = -1
        self._map_nodes: list[viser.SceneNodeHandle] = []
        self._roster: list[str] = []
        self._roster_drawn = -1
        self._pose_drawn: dict[str, int] = {}
        self._colors = np.zeros((0, 3), dtype=np.uint8)
        self._body: viser.BatchedMeshHandle | None = None
        self._wheels: viser.BatchedMeshHandle | None = None
        self._details: viser.BatchedMeshHandle | None = None
        self._dots: viser.LineSegmentsHandle | None = None
        self._pins: viser.LineSegmentsHandle | None = None
        # the label layer: robots and obstacles, merged where they would overlap
        self._overview = Overview.of(10.0, 7.0)
        self._labels: dict[str, _Label] = {}  # by the key of its first item
        self._labels_made = 0
        self._next_labels = 0.0
        self.trails = Trails(state)  # drawn at a rate of its own (the dashboard's)
        self._obstacles_drawn = -1
        self._obstacle_nodes: dict[str, viser.BoxHandle] = {}
        self._obstacle_drawn: dict[str, ObstaclePublic] = {}
        self._meshes = geometry.robot_meshes()
        self._yield_lines = FloorLines("/traffic/yields", 0.08, YIELD_RGB, 3.0)
        self._reserved_lines = FloorLines("/traffic/reserved", 0.05, RESERVED_RGB, 6.0)

    def draw_map(self, server: viser.ViserServer) -> None:
        with self.state.lock:
            version, view = self.state.map_version, self.state.map
        if version == self._map_drawn:
            return
        self._map_drawn = version
        for handle in self._map_nodes:
            handle.remove()
        self._map_nodes = []
        if view is None:
            return
        xmin, ymin, xmax, ymax = view.bounds
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        w, h = xmax - xmin, ymax - ymin
        floor = server.scene.add_grid(
            "/map/floor",
            width=w,
            height=h,
            cell_size=1.0,
            section_size=5.0,
            cell_color=(214, 218, 224),
            section_color=(160, 168, 180),
            plane_color=(246, 247, 249),
            plane_opacity=1.0,
            position=(cx, cy, 0.0),
        )
        self._map_nodes.append(floor)
        for i, f in enumerate(view.fixtures):
            height = FIXTURE_HEIGHT_M.get(f.kind, 1.0)
            box = server.scene.add_box(
                f"/map/fixtures/{i}",
                color=FIXTURE_RGB.get(f.kind, (205, 196, 176)),
                dimensions=(f.length_m, f.width_m, height),
                position=(f.cx, f.cy, height / 2),
                wxyz=geometry.wxyz_from_yaw(f.yaw),
            )
            self._map_nodes.append(box)
        span = max(w, h)
        # an overview of the whole floor, aimed right of its centre so that the panel on
        # the right covers as little of it as it can
        server.initial_camera.look_at = (cx + 0.1 * span, cy, 0.0)
        server.initial_camera.position = (cx + 0.1 * span, cy - 0.5 * span, 0.55 * span)
        self._overview = Overview.of(math.hypot(0.5 * span, 0.55 * span), 0.55 * span)

    def draw_fleet(self, server: viser.ViserServer) -> None:
        with self.state.lock:
            roster_version = self.state.roster_version
            ids = self.state.robot_ids()
            rows = [
                _Shown(r.robot_id, r.pose_version, r.x, r.y, r.theta, r.status)
                for r in (self.state.robots[i] for i in ids)
                if r.has_pose
            ]
        shown = [row.robot_id for row in rows]
        if shown != self._roster or roster_version != self._roster_drawn:
            self._rebuild_fleet(server, shown)
            self._roster_drawn = roster_version
        if not rows:
            return
        drawn = self._pose_drawn
        versions = {row.robot_id: row.pose_version for row in rows}
        if versions == drawn:
            return
        self._pose_drawn = versions
        n = len(rows)
        xy = np.zeros((n, 3), dtype=np.float32)
        xy[:, 0] = np.fromiter((row.x for row in rows), np.float32, n)
        xy[:, 1] = np.fromiter((row.y for row in rows), np.float32, n)
        wxyzs = geometry.wxyzs_from_yaws(np.fromiter((row.theta for row in rows), float, n))
        status = np.fromiter((STATUS_INDEX[row.status] for row in rows), np.intp, n)
        colors = STATUS_TABLE[status]
        assert self._body is not None and self._wheels is not None and self._details is not None
        for handle in (self._body, self._wheels, self._details):
            handle.batched_positions = xy
            handle.batched_wxyzs = wxyzs
        if not np.array_equal(colors, self._colors):
            self._body.batched_colors = colors
            self._colors = colors
        assert self._dots is not None and self._pins is not None
        line_rgb = LINE_STATUS_TABLE[status]
        self._dots.points, self._dots.colors = _markers(xy, line_rgb, PIN_BOTTOM_M, DOT_SPAN_M)
        self._pins.points, self._pins.colors = _markers(xy, line_rgb, PIN_TOP_M, None)

    def draw_labels(self, server: viser.ViserServer) -> None:
        """The robots' and the obstacles' labels, at label_hz (each label is a message of its
        own), merged where they would overlap at the overview camera."""
        now = time.monotonic()
        if now < self._next_labels:
            return
        try:
            self._place_labels(server)
        finally:
            # At label_hz, or slower when placing them costs more than a twentieth of the time
            # (a thousand robots): the render thread has the scene to draw too.
            spent = time.monotonic() - now
            self._next_labels = now + max(1.0 / self.label_hz, LABEL_BUDGET_INVERSE * spent)

    def _place_labels(self, server: viser.ViserServer) -> None:
        with self.state.lock:
            items = [
                LabelItem(f"robot:{r.robot_id}", r.robot_id, r.x, r.y, PIN_TOP_M, ROBOT_LABEL_SCALE)
                for r in (self.state.robots[i] for i in self.state.robot_ids())
                if r.has_pose
            ]
            items += [
                LabelItem(
                    f"obstacle:{i}",
                    f"obstacle {i}",
                    o.x,
                    o.y,
                    OBSTACLE_HEIGHT_M + 0.15,
                    OBSTACLE_LABEL_SCALE,
                )
                for i, o in sorted(self.state.obstacles.items())
            ]
            markers = [
                Marker(r.x, r.y, PIN_BOTTOM_M, DOT_PX + 2.0)
                for r in self.state.robots.values()
                if r.has_pose
            ]
        previous = {k: d.anchor for k, d in self._labels.items()}
        groups = declutter(items, self._overview, previous, markers)
        shown = {g.keys[0]: g for g in groups}
        for key in set(self._labels) - set(shown):
            self._labels.pop(key).handle.remove()
        for key, g in shown.items():
            drawn = self._labels.get(key)
            xyz = (g.x, g.y, g.z)
            if drawn is not None and (drawn.anchor, drawn.font_scale) != (g.anchor, g.font_scale):
                drawn.handle.remove()  # a label moved about its point: made anew
                drawn = None
            if drawn is None:
                # a name never used before: a label removed and made again under its old
                # name does not always show again
                self._labels_made += 1
                handle = server.scene.add_label(
                    f"/labels/{self._labels_made}", g.text, position=xyz, anchor=g.anchor,
                    font_screen_scale=g.font_scale,
                )  # fmt: skip
                self._labels[key] = _Label(handle, g.text, xyz, g.anchor, g.font_scale)
                continue
            if drawn.text != g.text:
                drawn.handle.text = drawn.text = g.text
            if math.hypot(xyz[0] - drawn.xyz[0], xyz[1] - drawn.xyz[1]) >= LABEL_STEP_M:
                drawn.handle.position = drawn.xyz = xyz

    def _rebuild_fleet(self, server: viser.ViserServer, ids: list[str]) -> None:
        """Batched meshes are sized by the fleet: a robot coming or going rebuilds them."""
        for handle in (self._body, self._wheels, self._details, self._dots, self._pins):
            if handle is not None:
                handle.remove()
        self._body = self._wheels = self._details = None
        self._dots = self._pins = None
        self._roster = list(ids)
        self._pose_drawn = {}
        self._colors = np.zeros((0, 3), dtype=np.uint8)
        if not ids:
            return
        n = len(ids)
        zeros, unit = np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        m = self._meshes
        self._body = server.scene.add_batched_meshes_simple(
            "/fleet/body", *m.body, batched_wxyzs=unit, batched_positions=zeros,
            batched_colors=np.tile(STATUS_RGB["idle"], (n, 1)).astype(np.uint8),
            flat_shading=True, lod="off",
        )  # fmt: skip
        self._wheels = server.scene.add_batched_meshes_simple(
            "/fleet/wheels", *m.wheels, batched_wxyzs=unit, batched_positions=zeros,
            batched_colors=(38, 41, 48), lod="off",
        )  # fmt: skip
        self._details = server.scene.add_batched_meshes_simple(
            "/fleet/details", *m.details, batched_wxyzs=unit, batched_positions=zeros,
            batched_colors=(226, 230, 236), flat_shading=True, lod="off",
        )  # fmt: skip
        # A marker that keeps its size on screen: a disc over the robot and a pin up to its
        # label, so that every robot is found at a glance on the whole floor.
        empty = np.zeros((n, 2, 3), dtype=np.float32)
        grey = np.tile(np.array(LINE_STATUS_RGB["idle"], dtype=np.uint8), (n, 2, 1))
        self._pins = server.scene.add_line_segments(
            "/fleet/pins", empty, grey, thickness=PIN_PX, thickness_units="screen"
        )
        self._dots = server.scene.add_line_segments(
            "/fleet/dots", empty, grey, thickness=DOT_PX, thickness_units="screen"
        )

    def draw_yields(self, server: viser.ViserServer) -> None:
        """Each yield: the stretch it keeps clear (a thick line on the waiting robot's route)
        and a line from where it waits to the robot it waits for."""
        with self.state.lock:
            segments: list[tuple[float, ...]] = []
            for y in self.state.yields:
                (x0, y0), (x1, y1) = y.zone
                hx, hy = y.hold
                segments.append((x0, y0, x1, y1))
                other = self.state.robots.get(y.for_robot)
                if other is not None:
                    segments.append((hx, hy, round(other.x, 1), round(other.y, 1)))
        self._yield_lines.draw(server, segments)

    def draw_reservations(self, server: viser.ViserServer) -> None:
        """Each robot's reserved stretch: a line on the floor from the robot along the
        route it holds, to the farthest point it may reach."""
        snap = RESERVED_SNAP_M
        with self.state.lock:
            segments: list[tuple[float, ...]] = []
            for rid, path in sorted(self.state.reservations.items()):
                robot = self.state.robots.get(rid)
                if robot is None:
                    continue
                at = (round(robot.x / snap) * snap, round(robot.y / snap) * snap)
                for a, b in zip([at, *path[:-1]], path, strict=True):
                    segments.append((*a, *b))
        self._reserved_lines.draw(server, segments)

    def draw_obstacles(self, server: viser.ViserServer) -> None:
        changed = self.state.obstacles_since(self._obstacles_drawn)
        if changed is None:
            return
        self._obstacles_drawn, obstacles = changed
        for obstacle_id in list(self._obstacle_nodes):
            if obstacles.get(obstacle_id) != self._obstacle_drawn.get(obstacle_id):
                self._obstacle_nodes.pop(obstacle_id).remove()  # gone, or moved
                self._obstacle_drawn.pop(obstacle_id, None)
        for obstacle_id, ob in obstacles.items():
            if obstacle_id in self._obstacle_nodes:
                continue
            self._obstacle_drawn[obstacle_id] = ob
            x, y, yaw = ob.x, ob.y, ob.yaw
            depth, width = ob.depth_m, ob.width_m
            safe = geometry.safe_name(obstacle_id)
            box = server.scene.add_box(
                f"/obstacles/{safe}/box",
                color=OBSTACLE_RGB,
                dimensions=(depth, width, OBSTACLE_HEIGHT_M),
                position=(x, y, OBSTACLE_HEIGHT_M / 2),
                wxyz=geometry.wxyz_from_yaw(yaw),
            )
            self._obstacle_nodes[obstacle_id] = box  # its label is in the label layer


def _markers(
    xy: np.ndarray, rgb: np.ndarray, z_top: float, dot_span_m: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """Segments (N, 2, 3) [m] and colours (N, 2, 3) of the robots' markers at `xy` (N, 2 or
    more) [m], coloured `rgb` (N, 3): each a pin from the dot up to `z_top`, or (with
    `dot_span_m`) a dot, a segment that short."""
    n = len(xy)
    pts = np.zeros((n, 2, 3), dtype=np.float32)
    pts[:, :, :2] = xy[:, None, :2]
    if dot_span_m is None:
        pts[:, 0, 2], pts[:, 1, 2] = PIN_BOTTOM_M, z_top
    else:
        pts[:, :, 2] = z_top
        pts[:, 1, 0] += dot_span_m
    return pts, np.repeat(rgb[:, None, :], 2, axis=1)
