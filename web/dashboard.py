"""The production manager's 3D dashboard: a viser server fed with the service's stream messages.

`Dashboard.publish(msg)` only updates `FleetState` (a lock, a few dict and list operations);
a render thread redraws what changed at `render_hz` (the scene) and `panel_hz` (the table, the
plots, the trails), each pass grouped with `server.atomic()`.
"""

from __future__ import annotations

import html
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
import rich
import viser
import viser.uplot as uplot

from web import geometry, plots
from web.fleet import FabMapLike, FleetState, MapView, RobotTrack, Status, robot_status

log = logging.getLogger(__name__)

STATUS_RGB: dict[Status, tuple[int, int, int]] = {
    "on_plan": (34, 160, 80),
    "catching_up": (37, 99, 235),
    "held": (234, 160, 8),
    "late": (220, 38, 38),
    "idle": (148, 156, 168),
}
STATUS_LABEL: dict[Status, str] = {
    "on_plan": "on plan",
    "catching_up": "catching up",
    "held": "waiting / bypassing",
    "late": "margin negative",
    "idle": "idle",
}
FIXTURE_HEIGHT_M = {"wall": 1.2, "equipment": 1.0}  # low enough to see robots behind them
FIXTURE_RGB = {"wall": (132, 140, 152), "equipment": (190, 202, 218)}
OBSTACLE_RGB = (249, 115, 22)
OBSTACLE_HEIGHT_M = 1.1
PATH_RGB = (71, 85, 105)
LABEL_HEIGHT_M = 0.95
RETIRE_AFTER_S = 30.0  # [s] a replaced chart stays (hidden) this long before it is removed
LABEL_STEP_M = 0.05  # [m] a label moves once its robot moved this far
TRAIL_CHUNK = 400  # trail points per line-segment node; full chunks are never resent
NotificationColor = Literal["red", "green", "blue", "gray"]
ALERT_COLOR: dict[str, NotificationColor] = {
    "margin_negative": "red",
    "mission_late": "red",
    "worker_failed": "red",
    "margin_recovered": "green",
    "mission_completed": "blue",
}
NO_OBSTACLE = "(none)"
NO_ROBOT = "(none)"


class ActionRefused(Exception):
    """An action the service refused (no access, no such obstacle...); the message says why."""


def _handshake_headers(server: viser.ViserServer, client_id: int) -> dict[str, str]:
    """The headers of a browser's websocket handshake (lower-case names). viser keeps them on
    its connection object only, a private attribute: when it is not there the headers read as
    none, and the browser gets the access of one that showed no credentials."""
    try:
        connection = server._websock_server._live_connections[client_id]
        request = connection.request
        if request is None:
            return {}
        return {k.lower(): v for k, v in request.headers.raw_items()}
    except (AttributeError, KeyError, TypeError):
        return {}


class Actions(Protocol):
    """What an operator can do from the dashboard; the service implements it thread-safely.

    `identify` turns the headers of a browser's websocket handshake into whoever it is (an
    object the dashboard keeps for that browser and hands back with each of its actions);
    an action that is not allowed raises `ActionRefused`."""

    def identify(self, handshake: Mapping[str, str]) -> object: ...

    def remove_obstacle(self, operator: object, obstacle_id: str) -> None: ...

    def drop_obstacle(self, operator: object, robot_id: str, ahead_m: float) -> None: ...


@dataclass(slots=True)
class _Plot:
    handle: viser.GuiUplotHandle
    y_range: tuple[float, float]
    key: str  # the robot it shows


@dataclass(slots=True)
class _ClientPanel:
    """One browser's own controls: which robot it looks at, whether its camera follows it."""

    client: viser.ClientHandle
    folder: viser.GuiFolderHandle
    robot: viser.GuiDropdownHandle[str]
    follow: viser.GuiCheckboxHandle
    operator: object = None  # who this browser is, as `Actions.identify` said
    v: _Plot | None = None  # v(t), made once the robot has data
    m: _Plot | None = None  # margin(t)
    drawn: tuple[str, int] = ("", -1)  # (robot, series version) on the plots
    retired: list[tuple[float, viser.GuiUplotHandle]] = field(default_factory=list)


@dataclass(slots=True)
class _TrailNodes:
    mission_id: str | None = None
    version: int = -1
    points: int = 0  # trail points drawn
    chunks: list[viser.LineSegmentsHandle] = field(default_factory=list)


class Dashboard:
    """The viser dashboard. Build it, `start()` it, `publish()` stream messages, `stop()` it."""

    def __init__(
        self,
        fab_map: FabMapLike | None,
        host: str = "127.0.0.1",
        port: int = 8080,
        actions: Actions | None = None,
        demo: bool = False,
        *,
        render_hz: float = 10.0,  # [Hz] scene updates
        panel_hz: float = 2.0,  # [Hz] table, plots
        label_hz: float = 5.0,  # [Hz] robot id labels
        trail_hz: float = 1.0,  # [Hz] paths and trails
    ) -> None:
        self.state = FleetState(MapView.from_map(fab_map) if fab_map is not None else None)
        self.host = host
        self.requested_port = port
        self.actions = actions
        self.demo = demo
        self.render_hz = render_hz
        self.panel_hz = panel_hz
        self.label_hz = label_hz
        self.trail_hz = trail_hz
        self._next_trails = 0.0
        self.render_cpu_s = 0.0  # [s] CPU time the render thread spent in its passes
        self.render_passes = 0
        self._server: viser.ViserServer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._clients: dict[int, _ClientPanel] = {}
        self._clients_lock = threading.Lock()
        # What the scene shows (render thread only).
        self._map_drawn = -1
        self._map_nodes: list[viser.SceneNodeHandle] = []
        self._roster: list[str] = []
        self._roster_drawn = -1
        self._pose_drawn: dict[str, int] = {}
        self._colors = np.zeros((0, 3), dtype=np.uint8)
        self._body: viser.BatchedMeshHandle | None = None
        self._wheels: viser.BatchedMeshHandle | None = None
        self._details: viser.BatchedMeshHandle | None = None
        self._labels: dict[str, viser.LabelHandle] = {}
        self._label_xy: dict[str, tuple[float, float]] = {}
        self._next_labels = 0.0
        self._paths: dict[str, tuple[int, viser.LineSegmentsHandle | None]] = {}
        self._trails: dict[str, _TrailNodes] = {}
        self._obstacles_drawn = -1
        self._obstacle_nodes: dict[str, tuple[viser.BoxHandle, viser.LabelHandle]] = {}
        self._obstacle_drawn: dict[str, dict[str, Any]] = {}
        self._alerts_sent = 0
        self._next_panel = 0.0
        self._meshes = geometry.robot_meshes()

    # -- the interface the service uses ------------------------------------------------

    @property
    def port(self) -> int:
        """The port the server bound (viser moves on when the requested one is taken)."""
        if self._server is None:
            raise RuntimeError("The dashboard is not started: call start() first.")
        return self._server.get_port()

    @property
    def server(self) -> viser.ViserServer:
        if self._server is None:
            raise RuntimeError("The dashboard is not started: call start() first.")
        return self._server

    def start(self) -> None:
        """Start the viser server and the render thread; returns once the server serves."""
        if self._server is not None:
            raise RuntimeError("The dashboard is already started.")
        # viser prints a banner with its own URL whatever `verbose` says: keep it out of the
        # service's output, which names the address browsers use (/dashboard/ on the API).
        with rich.get_console().capture():
            server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        self._server = server
        server.gui.set_panel_label("ontime")
        server.gui.configure_theme(
            show_share_button=False,
            show_logo=False,
            control_width="large",
            brand_color=(37, 99, 235),
        )
        # The default environment light washes the status colours out; dim it.
        server.scene.configure_environment_map("warehouse", environment_intensity=0.45)
        self._build_panel(server)
        server.on_client_connect(self._client_connected)
        server.on_client_disconnect(self._client_disconnected)
        self._render_pass(force_panel=True)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="ontime-dashboard", daemon=True)
        self._thread.start()
        log.info("viser on http://%s:%d", self.host, self.port)

    def publish(self, msg: Mapping[str, Any]) -> None:
        """Take one stream message (docs/streams.md); thread-safe, never blocks on rendering."""
        self.state.apply(msg)

    def stop(self) -> None:
        """Stop the render thread and the server; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    # -- render loop -------------------------------------------------------------------

    def _run(self) -> None:
        period = 1.0 / self.render_hz
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                self._render_pass()
            except Exception:  # a bad message must not take the dashboard down
                log.exception("dashboard render pass failed")
            self._stop.wait(max(0.0, period - (time.monotonic() - started)))

    def _render_pass(self, force_panel: bool = False) -> None:
        cpu0 = time.thread_time()
        server = self.server
        now = time.monotonic()
        panel_due = force_panel or now >= self._next_panel
        if panel_due:
            self._next_panel = now + 1.0 / self.panel_hz
        with server.atomic():
            self._draw_map(server)
            self._draw_fleet(server)
            self._draw_obstacles(server)
            self._send_alerts(server)
            self._follow_cameras()
            if force_panel or now >= self._next_trails:
                self._next_trails = now + 1.0 / self.trail_hz
                self._draw_paths_and_trails(server)
            if panel_due:
                self._draw_panel()
                self._draw_client_plots()
        self.render_cpu_s += time.thread_time() - cpu0
        self.render_passes += 1

    # -- scene ---------------------------------------------------------------------------

    def _draw_map(self, server: viser.ViserServer) -> None:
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

    def _draw_fleet(self, server: viser.ViserServer) -> None:
        with self.state.lock:
            roster_version = self.state.roster_version
            ids = self.state.robot_ids()
            rows = [
                (r.robot_id, r.pose_version, r.x, r.y, r.theta, r.status)
                for r in (self.state.robots[i] for i in ids)
                if r.has_pose
            ]
        shown = [row[0] for row in rows]
        if shown != self._roster or roster_version != self._roster_drawn:
            self._rebuild_fleet(server, shown)
            self._roster_drawn = roster_version
        if not rows:
            return
        changed = [row for row in rows if self._pose_drawn.get(row[0]) != row[1]]
        if not changed:
            return
        xy = np.array([[row[2], row[3], 0.0] for row in rows])
        wxyzs = geometry.wxyzs_from_yaws(np.array([row[4] for row in rows]))
        colors = np.array([STATUS_RGB[row[5]] for row in rows], dtype=np.uint8)
        assert self._body is not None and self._wheels is not None and self._details is not None
        for handle in (self._body, self._wheels, self._details):
            handle.batched_positions = xy
            handle.batched_wxyzs = wxyzs
        if not np.array_equal(colors, self._colors):
            self._body.batched_colors = colors
            self._colors = colors
        for robot_id, version, *_ in changed:
            self._pose_drawn[robot_id] = version
        # A label costs a message of its own (the meshes are batched): move it at label_hz,
        # and only if the robot moved.
        now = time.monotonic()
        if now < self._next_labels:
            return
        self._next_labels = now + 1.0 / self.label_hz
        for robot_id, _, x, y, _, _ in rows:
            old = self._label_xy.get(robot_id)
            if old is None or math.hypot(x - old[0], y - old[1]) >= LABEL_STEP_M:
                self._labels[robot_id].position = (x, y, LABEL_HEIGHT_M)
                self._label_xy[robot_id] = (x, y)

    def _rebuild_fleet(self, server: viser.ViserServer, ids: list[str]) -> None:
        """Batched meshes are sized by the fleet: a robot coming or going rebuilds them."""
        for handle in (self._body, self._wheels, self._details):
            if handle is not None:
                handle.remove()
        self._body = self._wheels = self._details = None
        for robot_id in set(self._labels) - set(ids):
            self._labels.pop(robot_id).remove()
            self._label_xy.pop(robot_id, None)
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
        for robot_id in ids:
            if robot_id not in self._labels:
                self._labels[robot_id] = server.scene.add_label(
                    f"/fleet/labels/{robot_id}",
                    robot_id,
                    position=(0.0, 0.0, LABEL_HEIGHT_M),
                    anchor="bottom-center",
                    font_screen_scale=0.9,
                )

    def _draw_paths_and_trails(self, server: viser.ViserServer) -> None:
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
                    (
                        robot_id, r.mission_id, r.trail_version, restart, first, n,
                        np.array(r.trail_x[first:]), np.array(r.trail_y[first:]),
                        [STATUS_RGB[st] for st in r.trail_status[first:]],
                    )
                )  # fmt: skip
        for robot_id, version, path_xy in paths:
            self._draw_path(server, robot_id, version, path_xy)
        for trail in trails:
            self._draw_trail(server, *trail)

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

    def _draw_trail(
        self,
        server: viser.ViserServer,
        robot_id: str,
        mission_id: str | None,
        version: int,
        restart: bool,
        first: int,
        n: int,
        xs: np.ndarray,
        ys: np.ndarray,
        rgbs: list[tuple[int, int, int]],
    ) -> None:
        """Chunk k holds trail points [k * TRAIL_CHUNK, (k + 1) * TRAIL_CHUNK]; a full chunk is
        never sent again, the last one is updated in place (cheaper than a new node)."""
        nodes = self._trails[robot_id]
        if restart:  # a new mission or a thinned trail: start over
            for chunk in nodes.chunks:
                chunk.remove()
            nodes.chunks = []
        nodes.mission_id, nodes.version, nodes.points = mission_id, version, n
        if n < 2:
            return
        rgb = np.asarray(rgbs, dtype=np.uint8)
        z = np.full(len(xs), 0.03)
        pts = np.stack([xs, ys, z], axis=1)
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
                        f"/trails/{_safe_name(robot_id)}/{k}", segments, colors, thickness=0.07
                    )
                )

    def _draw_obstacles(self, server: viser.ViserServer) -> None:
        with self.state.lock:
            version = self.state.obstacles_version
            if version == self._obstacles_drawn:
                return
            obstacles = {k: dict(v) for k, v in self.state.obstacles.items()}
        self._obstacles_drawn = version
        for obstacle_id in list(self._obstacle_nodes):
            if obstacles.get(obstacle_id) != self._obstacle_drawn.get(obstacle_id):
                for handle in self._obstacle_nodes.pop(obstacle_id):  # gone, or moved
                    handle.remove()
                self._obstacle_drawn.pop(obstacle_id, None)
        for obstacle_id, ob in obstacles.items():
            if obstacle_id in self._obstacle_nodes:
                continue
            self._obstacle_drawn[obstacle_id] = ob
            x, y = float(ob.get("x", 0.0)), float(ob.get("y", 0.0))
            yaw = float(ob.get("yaw", 0.0) or 0.0)
            depth, width = float(ob.get("depth_m", 0.5)), float(ob.get("width_m", 0.5))
            safe = _safe_name(obstacle_id)
            box = server.scene.add_box(
                f"/obstacles/{safe}/box",
                color=OBSTACLE_RGB,
                dimensions=(depth, width, OBSTACLE_HEIGHT_M),
                position=(x, y, OBSTACLE_HEIGHT_M / 2),
                wxyz=geometry.wxyz_from_yaw(yaw),
            )
            label = server.scene.add_label(
                f"/obstacles/{safe}/label",
                f"obstacle {obstacle_id}",
                position=(x, y, OBSTACLE_HEIGHT_M + 0.15),
                anchor="bottom-center",
                font_screen_scale=0.8,
            )
            self._obstacle_nodes[obstacle_id] = (box, label)
        self._update_obstacle_controls(obstacles)

    # -- panel ---------------------------------------------------------------------------

    def _build_panel(self, server: viser.ViserServer) -> None:
        gui = server.gui
        legend = " ".join(
            f'<span style="white-space:nowrap;margin-right:8px">'
            f'<span style="display:inline-block;width:10px;height:10px;border-radius:2px;'
            f'background:rgb{STATUS_RGB[s]};margin-right:3px"></span>{STATUS_LABEL[s]}</span>'
            for s in STATUS_RGB
        )
        self._header = gui.add_html("", order=1)
        gui.add_html(f'<div style="font-size:12px;padding:0 4px">{legend}</div>', order=2)
        with gui.add_folder("Fleet", order=10):
            self._table = gui.add_html("", order=11)
        with gui.add_folder("Obstacles", order=40):
            self._obstacle_list = gui.add_html("", order=41)
            self._obstacle_pick = gui.add_dropdown("Obstacle", (NO_OBSTACLE,), order=42)
            self._remove_button = gui.add_button(
                "Remove obstacle", disabled=True, color="orange", order=43,
                hint="An operator moved it away: the waiting robot goes on.",
            )  # fmt: skip
        self._remove_button.on_click(self._remove_clicked)
        self._drop_button: viser.GuiButtonHandle | None = None
        if self.demo:
            with gui.add_folder("Demo", order=50):
                self._drop_ahead = gui.add_number(
                    "Ahead [m]", initial_value=3.0, min=0.5, max=20.0, step=0.5, order=51
                )
                self._drop_button = gui.add_button(
                    "Drop obstacle ahead of robot", color="red", order=52,
                    hint="Puts an obstacle on the selected robot's path.",
                )  # fmt: skip
            self._drop_button.on_click(self._drop_clicked)
        with gui.add_folder("Alerts", order=60):
            self._alert_log = gui.add_html(_muted("No alerts yet."), order=61)
        self._table_html = ""
        self._header_html = ""
        self._alerts_html = ""

    def _client_connected(self, client: viser.ClientHandle) -> None:
        gui = client.gui
        with self.state.lock:
            ids = self.state.robot_ids()
        folder = gui.add_folder("Selected robot", order=20)
        with folder:
            robot = gui.add_dropdown("Robot", tuple(ids) or (NO_ROBOT,), order=21)
            follow = gui.add_checkbox("Follow with camera", False, order=22)
        operator = (
            self.actions.identify(_handshake_headers(self.server, client.client_id))
            if self.actions is not None
            else None
        )
        panel = _ClientPanel(client, folder, robot, follow, operator)

        @follow.on_update
        def _(_: Any) -> None:
            if follow.value:
                self._aim_camera(panel, jump=True)

        @robot.on_update
        def _(_: Any) -> None:
            if follow.value:
                self._aim_camera(panel, jump=True)

        with self._clients_lock:
            self._clients[client.client_id] = panel

    def _client_disconnected(self, client: viser.ClientHandle) -> None:
        with self._clients_lock:
            self._clients.pop(client.client_id, None)

    def _panels(self) -> list[_ClientPanel]:
        with self._clients_lock:
            return list(self._clients.values())

    def _draw_panel(self) -> None:
        with self.state.lock:
            ids = self.state.robot_ids()
            robots = [self.state.robots[i] for i in ids]
            rows = [_row(r, self.state.missions.get(r.mission_id or "")) for r in robots]
            map_name = self.state.map.name if self.state.map else ""
            n_obstacles = len(self.state.obstacles)
            alerts = [a for _, a in self.state.alerts][-8:]
        late = sum(1 for row in rows if row["late"])
        header = (
            f'<div style="padding:0 4px"><b>ontime</b> · map <b>{html.escape(map_name)}</b> · '
            f"{_count(len(rows), 'robot')} · "
            + (f'<b style="color:rgb{STATUS_RGB["late"]}">{late} late</b>' if late else "0 late")
            + f" · {_count(n_obstacles, 'obstacle')}</div>"
        )
        if header != self._header_html:
            self._header.content = self._header_html = header
        table = _table_html(rows)
        if table != self._table_html:
            self._table.content = self._table_html = table
        alerts_html = _alerts_html(alerts)
        if alerts_html != self._alerts_html:
            self._alert_log.content = self._alerts_html = alerts_html
        options = tuple(ids) or (NO_ROBOT,)
        for panel in self._panels():
            if panel.robot.options != options:
                panel.robot.options = options

    def _draw_client_plots(self) -> None:
        now = time.monotonic()
        for panel in self._panels():
            robot_id = panel.robot.value
            with self.state.lock:
                track = self.state.robots.get(robot_id)
                if track is None or panel.drawn == (robot_id, track.series_version):
                    continue
                panel.drawn = (robot_id, track.series_version)
                key = robot_id  # not the mission: a new mission reuses the charts
                v = plots.velocity_series(track)
                m = plots.margin_series(track)
            with panel.client.atomic(), panel.folder:
                panel.v = self._plot(panel, panel.v, key, v, _roomy_v_range, _add_v_plot, now)
                panel.m = self._plot(panel, panel.m, key, m, _roomy_m_range, _add_m_plot, now)
            for retired_at, handle in list(panel.retired):
                if now - retired_at > RETIRE_AFTER_S:
                    handle.remove()
                    panel.retired.remove((retired_at, handle))

    @staticmethod
    def _plot(
        panel: _ClientPanel,
        plot: _Plot | None,
        key: str,
        series: plots.Series,
        roomy: Any,
        add: Any,
        now: float,
    ) -> _Plot:
        """Update a chart's data; make it anew for another robot, or when its data outgrow its
        y range. uPlot keeps growing with new data but stops once its scales or
        series change, so those are fixed per chart, with room to spare."""
        lo, hi = _data_range(series)
        if plot is not None and plot.key == key and plot.y_range[0] <= lo and hi <= plot.y_range[1]:
            plot.handle.data = series.data
            return plot
        y_range = roomy(lo, hi)
        if plot is not None:
            if plot.key == key:
                y_range = _union(y_range, plot.y_range)
            # Removed later, not now: viser drops a chart's creation still waiting for a
            # lagging browser when it is removed, but not its data updates, which the
            # browser then reports as errors.
            plot.handle.visible = False
            panel.retired.append((now, plot.handle))
        return _Plot(add(panel.client.gui, y_range, series.data), y_range, key)

    def _update_obstacle_controls(self, obstacles: dict[str, dict[str, Any]]) -> None:
        ids = sorted(obstacles)
        # Only on change: setting the options re-renders the dropdown (and closes it if open).
        options = tuple(ids) or (NO_OBSTACLE,)
        if self._obstacle_pick.options != options:
            self._obstacle_pick.options = options
        disabled = not ids or self.actions is None
        if self._remove_button.disabled != disabled:
            self._remove_button.disabled = disabled
        items = "".join(
            f"<li><b>{html.escape(i)}</b> at ({float(o.get('x', 0)):.1f}, "
            f"{float(o.get('y', 0)):.1f}) m"
            + (f", ahead of {html.escape(str(o['robot_id']))}" if o.get("robot_id") else "")
            + "</li>"
            for i, o in sorted(obstacles.items())
        )
        content = (
            f'<ul style="margin:0 0 0 4px;padding-left:16px;font-size:13px">{items}</ul>'
            if items
            else _muted("No obstacles on the floor.")
        )
        if self._obstacle_list.content != content:
            self._obstacle_list.content = content

    def _operator(self, event: Any) -> object:
        """Who clicked: the browser's operator, or no one (a click before its connect
        callback ran, or from a browser the dashboard does not know)."""
        with self._clients_lock:
            panel = self._clients.get(event.client_id) if event.client_id is not None else None
        return panel.operator if panel is not None else None

    def _remove_clicked(self, event: Any) -> None:
        obstacle_id = self._obstacle_pick.value
        if self.actions is None or obstacle_id == NO_OBSTACLE:
            return
        self._act(
            event,
            "Could not remove the obstacle",
            lambda: self.actions.remove_obstacle(self._operator(event), obstacle_id),
        )

    def _drop_clicked(self, event: Any) -> None:
        with self._clients_lock:
            panel = self._clients.get(event.client_id) if event.client_id is not None else None
        robot_id = panel.robot.value if panel is not None else NO_ROBOT
        if self.actions is None or robot_id == NO_ROBOT:
            return
        ahead_m = float(self._drop_ahead.value)
        self._act(
            event,
            "Could not drop an obstacle",
            lambda: self.actions.drop_obstacle(self._operator(event), robot_id, ahead_m),
        )

    def _act(self, event: Any, title: str, action: Any) -> None:
        try:
            action()
        except ActionRefused as exc:
            log.info("%s: %s", title, exc)
            self._notify(event, title, str(exc))
        except Exception as exc:
            log.exception(title)
            self._notify(event, title, str(exc))

    def _notify(self, event: Any, title: str, body: str) -> None:
        if event.client is not None:
            event.client.add_notification(title, body, color="red", auto_close_seconds=10)

    # -- alerts and cameras ----------------------------------------------------------------

    def _send_alerts(self, server: viser.ViserServer) -> None:
        with self.state.lock:
            new = self.state.alerts_after(self._alerts_sent)
        if not new:
            return
        self._alerts_sent = new[-1][0]
        clients = list(server.get_clients().values())
        for _, alert in new:
            title, body = _alert_text(alert)
            kind = str(alert.get("type"))
            bad = ALERT_COLOR.get(kind) == "red"
            for client in clients:
                client.add_notification(
                    title,
                    body,
                    color=ALERT_COLOR.get(kind, "gray"),
                    auto_close_seconds=60.0 if bad else 8.0,
                )

    def _follow_cameras(self) -> None:
        for panel in self._panels():
            if panel.follow.value:
                self._aim_camera(panel, jump=False)

    def _aim_camera(self, panel: _ClientPanel, jump: bool) -> None:
        with self.state.lock:
            track = self.state.robots.get(panel.robot.value)
            if track is None or not track.has_pose:
                return
            target = np.array([track.x, track.y, 0.3])
        camera = panel.client.camera
        with panel.client.atomic():
            if jump:
                camera.look_at = target
                camera.position = target + np.array([-4.0, -4.0, 3.5])
                camera.look_at = target
            else:
                delta = target - np.asarray(camera.look_at)
                if float(np.abs(delta).max()) > 1e-3:
                    camera.position = np.asarray(camera.position) + delta


# -- formatting ------------------------------------------------------------------------


def _safe_name(s: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in s)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _muted(text: str) -> str:
    return f'<div style="color:#6b7280;font-size:13px;padding:0 4px">{html.escape(text)}</div>'


def _fmt(value: float | None, fmt: str = "{:.1f}") -> str:
    return "–" if value is None or not math.isfinite(value) else fmt.format(value)


def _row(r: RobotTrack, mission: Mapping[str, Any] | None) -> dict[str, Any]:
    n_legs = len(mission.get("waypoints") or ()) if mission else 0
    leg = "–" if r.leg is None else (f"{r.leg}/{n_legs}" if n_legs else str(r.leg))
    status = robot_status(r.mode, r.margin_s)
    return {
        "robot": r.robot_id,
        "mission": r.mission_id or "–",
        "leg": leg,
        "mode": r.mode if r.has_pose else "–",
        "lateness": _fmt(r.lateness_s),
        "margin": _fmt(r.margin_s),
        "late": status == "late",
        "status": status,
    }


def _table_html(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return _muted("No robots reported yet.")
    head = "".join(
        f'<th style="text-align:{a};padding:2px 4px;border-bottom:1px solid #d1d5db">{h}</th>'
        for h, a in (
            ("Robot", "left"), ("Mission", "left"), ("Leg", "right"), ("Mode", "left"),
            ("Late [s]", "right"), ("Margin [s]", "right"),
        )
    )  # fmt: skip
    body = []
    for row in rows:
        rgb = STATUS_RGB[row["status"]]
        dot = (
            f'<span style="display:inline-block;width:8px;height:8px;border-radius:4px;'
            f'background:rgb{rgb};margin-right:4px"></span>'
        )
        style = ' style="background:#fee2e2"' if row["late"] else ""
        margin_style = f"color:rgb{STATUS_RGB['late']};font-weight:700" if row["late"] else ""
        cells = (
            f'<td style="padding:1px 4px">{dot}{html.escape(row["robot"])}</td>'
            f'<td style="padding:1px 4px">{html.escape(row["mission"])}</td>'
            f'<td style="padding:1px 4px;text-align:right">{row["leg"]}</td>'
            f'<td style="padding:1px 4px">{html.escape(row["mode"])}</td>'
            f'<td style="padding:1px 4px;text-align:right">{row["lateness"]}</td>'
            f'<td style="padding:1px 4px;text-align:right;{margin_style}">{row["margin"]}</td>'
        )
        late_attr = ' data-late="true"' if row["late"] else ""
        body.append(f'<tr data-robot="{html.escape(row["robot"])}"{late_attr}{style}>{cells}</tr>')
    return (
        '<div style="max-height:320px;overflow:auto;padding:0 4px">'
        '<table class="ontime-fleet" style="width:100%;border-collapse:collapse;font-size:12px;'
        'font-variant-numeric:tabular-nums;white-space:nowrap">'
        f"<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table></div>"
    )


def _alert_text(alert: Mapping[str, Any]) -> tuple[str, str]:
    kind = str(alert.get("type"))
    robot = str(alert.get("robot_id") or "?")
    margin = alert.get("margin_s")
    titles = {
        "margin_negative": f"{robot}: predicted late",
        "mission_late": f"{robot}: mission late",
        "margin_recovered": f"{robot}: back within its margin",
        "mission_completed": f"{robot}: mission completed",
        "worker_failed": f"{robot}: worker failed",
    }
    title = titles.get(kind, f"{robot}: {kind}")
    body = str(alert.get("message") or "")
    if not body and isinstance(margin, int | float):
        body = f"margin {margin:.1f} s"
    return title, body


def _alerts_html(alerts: list[dict[str, Any]]) -> str:
    if not alerts:
        return _muted("No alerts yet.")
    items = []
    for alert in reversed(alerts):
        title, body = _alert_text(alert)
        bad = ALERT_COLOR.get(str(alert.get("type"))) == "red"
        color = f"rgb{STATUS_RGB['late']}" if bad else "#374151"
        when = str(alert.get("time") or "")[11:19]
        items.append(
            f'<li style="color:{color}"><b>{html.escape(title)}</b> '
            f"{html.escape(body)} <span style='color:#9ca3af'>{html.escape(when)}</span></li>"
        )
    return (
        '<ul class="ontime-alerts" style="margin:0;padding-left:16px;font-size:12px">'
        f"{''.join(items)}</ul>"
    )


V_COLORS = {"planned": "#64748b", "reconfigured": "#f97316", "measured": "#2563eb"}


def _v_series(labels: tuple[str, ...]) -> tuple[uplot.Series, ...]:
    series: list[uplot.Series] = [uplot.Series(label="t [s]")]
    for label in labels:
        if label == "planned":
            series.append(uplot.Series(label=label, stroke=V_COLORS[label], width=2, dash=(6, 4)))
        elif label == "measured":
            series.append(uplot.Series(label=label, stroke=V_COLORS[label], width=1.5))
        else:
            series.append(uplot.Series(label=label, stroke=V_COLORS["reconfigured"], width=2))
    return tuple(series)


def _m_series() -> tuple[uplot.Series, ...]:
    return (
        uplot.Series(label="t [s]"),
        uplot.Series(label="margin", stroke="#16a34a", width=2),
        uplot.Series(label="deadline", stroke="#dc2626", width=1, dash=(4, 4)),
    )


def _data_range(series: plots.Series) -> tuple[float, float]:
    finite = [y[np.isfinite(y)] for y in series.ys]
    values = np.concatenate(finite) if finite else np.zeros(0)
    return (float(values.min()), float(values.max())) if values.size else (0.0, 0.0)


def _roomy_v_range(lo: float, hi: float) -> tuple[float, float]:
    """From 0 to well above the top: a re-plan at the max limits goes ~1.5x the planned."""
    return (min(0.0, _nice((lo, lo), 0.5)[0]), _nice((0.0, max(1.0, 1.45 * hi)), 0.5)[1])


def _roomy_m_range(lo: float, hi: float) -> tuple[float, float]:
    """Room below zero for the delays to come, and above the margin at the start."""
    top = max(10.0, 1.1 * hi)
    bottom = min(-10.0, -0.5 * top, 1.2 * lo)
    return _nice((bottom, top), 5.0)


def _add_v_plot(
    gui: viser.GuiApi, y_range: tuple[float, float], data: tuple[np.ndarray, ...]
) -> viser.GuiUplotHandle:
    return gui.add_uplot(
        data,
        _v_series(("planned", "reconfigured", "measured")),
        title="v(t) [m/s]: planned, reconfigured, measured",
        scales=_scales(y_range),
        legend=uplot.Legend(show=True),
        aspect=2.0,
        order=23,
    )


def _add_m_plot(
    gui: viser.GuiApi, y_range: tuple[float, float], data: tuple[np.ndarray, ...]
) -> viser.GuiUplotHandle:
    return gui.add_uplot(
        data,
        _m_series(),
        title="margin(t) [s]",
        scales=_scales(y_range),
        legend=uplot.Legend(show=True),
        aspect=2.0,
        order=24,
    )


def _scales(y_range: tuple[float, float]) -> dict[str, uplot.Scale]:
    return {"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(range=y_range)}


def _union(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    return (min(a[0], b[0]), max(a[1], b[1]))


def _nice(y_range: tuple[float, float], step: float) -> tuple[float, float]:
    """The range widened to multiples of `step`, so that it rarely changes."""
    lo, hi = y_range
    return (math.floor(lo / step) * step, math.ceil(hi / step) * step)
