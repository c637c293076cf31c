"""The dashboard's side panel: fleet table, alerts, operator actions, each browser's controls."""

from __future__ import annotations

import html
import logging
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any, Protocol, runtime_checkable

import numpy as np
import viser

from service.sink import ActionRefused
from web import charts, schedule
from web.charts import RobotCharts
from web.lateness import LatenessSummary
from web.panelhtml import (
    ALERT_COLOR,
    alert_text,
    alerts_html,
    count_text,
    fleet_row,
    muted,
    on_time_html,
    table_html,
)
from web.state import FleetState
from web.style import STATUS_LABEL, STATUS_RGB, stylesheet

log = logging.getLogger(__name__)

NO_OBSTACLE = "(none)"
NO_ROBOT = "(none)"
HISTORY_WINDOW = timedelta(hours=24)  # the header's on-time figures cover this
HISTORY_PERIOD_S = 15.0  # [s] wall between two reads of the service's history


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


@runtime_checkable
class History(Protocol):
    """The service's history, as the dashboard reads it (from any thread)."""

    def lateness(self, since: datetime) -> Mapping[str, Any]:
        """What GET /history/lateness?since=`since` answers, as JSON."""
        ...


@runtime_checkable
class ObstacleHistory(History, Protocol):
    """A history that also knows the fab's obstacles per zone (the zone layer, web/zones.py,
    reads it from a thread of its own). A protocol of its own, so that a history without it
    still serves the header."""

    def obstacles(self) -> Mapping[str, Any]:
        """What GET /history/obstacles answers, as JSON: the obstacle model per zone."""
        ...


@dataclass(slots=True)
class ClientPanel:
    """One browser's own controls: which robot it looks at, whether its camera follows it."""

    client: viser.ClientHandle
    folder: viser.GuiFolderHandle
    robot: viser.GuiDropdownHandle[str]
    follow: viser.GuiCheckboxHandle
    operator: object = None  # who this browser is, as `Actions.identify` said
    charts: RobotCharts = field(default_factory=RobotCharts)


class Panel:
    """The GUI of the dashboard. `build(server)` once, then the `draw_*` methods redraw what
    changed (render thread); viser calls the client and button callbacks on its own threads."""

    def __init__(
        self,
        state: FleetState,
        actions: Actions | None,
        demo: bool,
        history: History | None = None,
    ) -> None:
        self.state = state
        self.actions = actions
        self.demo = demo
        # The service's history if it offers one (passed, or as a part of its actions);
        # else the header counts the missions the dashboard saw end.
        if history is None and isinstance(actions, History):
            history = actions
        self.history = history
        self._history_summary: LatenessSummary | None = None
        self._history_next = 0.0  # [s] monotonic: when to read the history again
        self._history_busy = threading.Event()
        self._clients: dict[int, ClientPanel] = {}
        self._clients_lock = threading.Lock()
        self._server: viser.ViserServer | None = None
        self._alerts_sent = 0
        self._obstacles_drawn = -1
        self._table_html = ""
        self._header_html = ""
        self._alerts_html = ""
        self._schedule_html = ""

    # -- building ------------------------------------------------------------------------

    def build(self, server: viser.ViserServer) -> None:
        self._server = server
        gui = server.gui
        gui.add_html(f"<style>{stylesheet()}</style>", order=0)
        legend = " ".join(
            f'<span class="ontime-legend-item"><span class="ontime-swatch ontime-status-{s}">'
            f"</span>{STATUS_LABEL[s]}</span>"
            for s in STATUS_RGB
        )
        self._header = gui.add_html("", order=1)
        gui.add_html(f'<div class="ontime-legend">{legend}</div>', order=2)
        with gui.add_folder("Fleet", order=10):
            self._table = gui.add_html("", order=11)
        with gui.add_folder("Schedule", order=15):
            self._schedule = gui.add_html(muted("No running or queued missions."), order=16)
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
            self._alert_log = gui.add_html(muted("No alerts yet."), order=61)
        server.on_client_connect(self._client_connected)
        server.on_client_disconnect(self._client_disconnected)

    def _client_connected(self, client: viser.ClientHandle) -> None:
        gui = client.gui
        with self.state.lock:
            ids = self.state.robot_ids()
        folder = gui.add_folder("Selected robot", order=20)
        with folder:
            robot = gui.add_dropdown("Robot", tuple(ids) or (NO_ROBOT,), order=21)
            follow = gui.add_checkbox("Follow with camera", False, order=22)
        operator = (
            self.actions.identify(_handshake_headers(self._server, client.client_id))
            if self.actions is not None and self._server is not None
            else None
        )
        panel = ClientPanel(client, folder, robot, follow, operator)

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

    def _panels(self) -> list[ClientPanel]:
        with self._clients_lock:
            return list(self._clients.values())

    # -- drawing -------------------------------------------------------------------------

    def draw_table(self) -> None:
        """The header, the fleet table, the schedule, the alert log and each browser's
        robot choices."""
        now = datetime.now(UTC)
        with self.state.lock:
            ids = self.state.robot_ids()
            robots = [self.state.robots[i] for i in ids]
            rows = [fleet_row(r, self.state.missions.get(r.mission_id or "")) for r in robots]
            map_name = self.state.map.name if self.state.map else ""
            n_obstacles = len(self.state.obstacles)
            alerts = [a for _, a in self.state.alerts][-8:]
            live = self.state.live_missions()
            margins = {r.robot_id: r.margin_s for r in robots}
            seen = LatenessSummary.from_ended(list(self.state.ended), now - HISTORY_WINDOW)
        late = sum(1 for row in rows if row.late)
        header = (
            f'<div class="ontime-header"><b>ontime</b> · map <b>{html.escape(map_name)}</b> · '
            f"{count_text(len(rows), 'robot')} · "
            + (f'<b class="ontime-late">{late} late</b>' if late else "0 late")
            + f" · {count_text(n_obstacles, 'obstacle')}</div>"
            + on_time_html(self._lateness_summary(now) or seen)
        )
        if header != self._header_html:
            self._header.content = self._header_html = header
        table = table_html(rows)
        if table != self._table_html:
            self._table.content = self._table_html = table
        plan = schedule.schedule_svg(schedule.schedule_rows(live, now, margins), now)
        if plan != self._schedule_html:
            self._schedule.content = self._schedule_html = plan
        log_html = alerts_html(alerts)
        if log_html != self._alerts_html:
            self._alert_log.content = self._alerts_html = log_html
        options = tuple(ids) or (NO_ROBOT,)
        for panel in self._panels():
            if panel.robot.options != options:
                panel.robot.options = options

    def _lateness_summary(self, now: datetime) -> LatenessSummary | None:
        """The latest summary read from the service's history; reads it again, on a thread of
        its own (the render thread never waits for the database), every HISTORY_PERIOD_S."""
        history = self.history
        if history is None:
            return None
        mono = time.monotonic()
        if mono >= self._history_next and not self._history_busy.is_set():
            self._history_next = mono + HISTORY_PERIOD_S
            self._history_busy.set()

            def read() -> None:
                try:
                    summary = LatenessSummary.from_report(history.lateness(now - HISTORY_WINDOW))
                    if summary is not None:
                        self._history_summary = summary
                except Exception:
                    log.exception("Could not read the lateness history.")
                finally:
                    self._history_busy.clear()

            threading.Thread(target=read, name="ontime-dashboard-history", daemon=True).start()
        return self._history_summary

    def draw_charts(self) -> None:
        """Each browser's v(t) and margin(t) of the robot it selected, if they changed."""
        now = time.monotonic()
        for panel in self._panels():
            robot_id = panel.robot.value
            with self.state.lock:
                track = self.state.robots.get(robot_id)
                if track is None or panel.charts.drawn == (robot_id, track.series_version):
                    continue
                panel.charts.drawn = (robot_id, track.series_version)
                v = charts.velocity_series(track)
                m = charts.margin_series(track)
            with panel.client.atomic(), panel.folder:
                # keyed by the robot, not the mission: a new mission reuses the charts
                panel.charts.draw(panel.client.gui, robot_id, v, m, now)
            panel.charts.remove_retired(now)

    def draw_obstacles(self) -> None:
        """The obstacle list and the remove control, when the obstacles changed."""
        changed = self.state.obstacles_since(self._obstacles_drawn)
        if changed is None:
            return
        self._obstacles_drawn, obstacles = changed
        ids = sorted(obstacles)
        # Only on change: setting the options re-renders the dropdown (and closes it if open).
        options = tuple(ids) or (NO_OBSTACLE,)
        if self._obstacle_pick.options != options:
            self._obstacle_pick.options = options
        disabled = not ids or self.actions is None
        if self._remove_button.disabled != disabled:
            self._remove_button.disabled = disabled
        items = "".join(
            f"<li><b>{html.escape(i)}</b> at ({o.x:.1f}, {o.y:.1f}) m"
            + (f", ahead of {html.escape(o.robot_id)}" if o.robot_id else "")
            + "</li>"
            for i, o in sorted(obstacles.items())
        )
        content = (
            f'<ul class="ontime-obstacles">{items}</ul>'
            if items
            else muted("No obstacles on the floor.")
        )
        if self._obstacle_list.content != content:
            self._obstacle_list.content = content

    def send_alerts(self, server: viser.ViserServer) -> None:
        """Every new alert as a notification in every open browser."""
        with self.state.lock:
            new = self.state.alerts_after(self._alerts_sent)
        if not new:
            return
        self._alerts_sent = new[-1][0]
        clients = list(server.get_clients().values())
        for _, alert in new:
            title, body = alert_text(alert)
            kind = alert.type
            bad = ALERT_COLOR.get(kind) == "red"
            for client in clients:
                client.add_notification(
                    title,
                    body,
                    color=ALERT_COLOR.get(kind, "gray"),
                    auto_close_seconds=60.0 if bad else 8.0,
                )

    def follow_cameras(self) -> None:
        for panel in self._panels():
            if panel.follow.value:
                self._aim_camera(panel, jump=False)

    def _aim_camera(self, panel: ClientPanel, jump: bool) -> None:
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

    # -- operator actions ----------------------------------------------------------------

    def _operator(self, event: Any) -> object:
        """Who clicked: the browser's operator, or no one (a click before its connect
        callback ran, or from a browser the dashboard does not know)."""
        with self._clients_lock:
            panel = self._clients.get(event.client_id) if event.client_id is not None else None
        return panel.operator if panel is not None else None

    def _remove_clicked(self, event: Any) -> None:
        obstacle_id = self._obstacle_pick.value
        actions = self.actions
        if actions is None or obstacle_id == NO_OBSTACLE:
            return
        self._act(
            event,
            "Could not remove the obstacle",
            lambda: actions.remove_obstacle(self._operator(event), obstacle_id),
        )

    def _drop_clicked(self, event: Any) -> None:
        with self._clients_lock:
            panel = self._clients.get(event.client_id) if event.client_id is not None else None
        robot_id = panel.robot.value if panel is not None else NO_ROBOT
        actions = self.actions
        if actions is None or robot_id == NO_ROBOT:
            return
        ahead_m = float(self._drop_ahead.value)
        self._act(
            event,
            "Could not drop an obstacle",
            lambda: actions.drop_obstacle(self._operator(event), robot_id, ahead_m),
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
