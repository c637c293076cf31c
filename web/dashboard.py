"""The production manager's 3D dashboard: a viser server fed with the service's stream messages.

`Dashboard.publish(msg)` only updates `FleetState` (a lock, a few dict and list operations);
a render thread redraws what changed at `render_hz` (the scene) and `panel_hz` (the table, the
charts), `trail_hz` (paths and trails), each pass grouped with `server.atomic()`. What is
drawn lives in web/scene.py (3D; web/trails.py its paths and trails), web/panel.py (the side
panel, web/charts.py its charts) and web/zones.py (the zone layer: the obstacle history per
zone, read on a thread of its own) and web/reliability.py (the forecast's reliability
diagram, from the forecasts' history).
"""

from __future__ import annotations

import logging
import threading
import time

import rich
import viser

from service.messages import StreamMessage
from service.sink import ActionRefused
from web.mapview import FabMapLike, MapView
from web.panel import Actions, History, ObstacleHistory, Panel
from web.reliability import CALIBRATION_PERIOD_S, ForecastHistory, ReliabilityPanel
from web.scene import Scene
from web.state import FleetState
from web.track import StateLimits
from web.zones import ZONE_PERIOD_S, ZoneLayer

log = logging.getLogger(__name__)

TRAIL_BUDGET_INVERSE = 40.0  # trail passes take at most 1/40 of the render thread's time
PANEL_BUDGET_INVERSE = 40.0  # the table, charts and zones at most 1/40 of it

__all__ = [
    "ActionRefused",
    "Actions",
    "Dashboard",
    "ForecastHistory",
    "History",
    "ObstacleHistory",
]


class Dashboard:
    """The viser dashboard. Build it, `start()` it, `publish()` stream messages, `stop()` it
    (the service's `StreamSink`)."""

    def __init__(
        self,
        fab_map: FabMapLike | None,
        host: str = "127.0.0.1",
        port: int = 8080,
        actions: Actions | None = None,
        demo: bool = False,
        *,
        render_hz: float = 10.0,  # [Hz] scene updates
        panel_hz: float = 2.0,  # [Hz] table, charts
        label_hz: float = 5.0,  # [Hz] robot and obstacle labels
        trail_hz: float = 1.0,  # [Hz] paths and trails
        limits: StateLimits | None = None,  # what the state keeps (its defaults if None)
        history: History | None = None,  # the service's history (else `actions`, if it is one);
        # the zone layer reads it too if it is an ObstacleHistory
        zone_period_s: float = ZONE_PERIOD_S,  # [s] wall between two reads of the zone layer
        # [s] wall between two reads of the forecasts' history (if it is a ForecastHistory)
        calibration_period_s: float = CALIBRATION_PERIOD_S,
    ) -> None:
        view = MapView.from_map(fab_map) if fab_map is not None else None
        self.state = FleetState(view, limits or StateLimits())
        self.host = host
        self.requested_port = port
        self.actions = actions
        self.demo = demo
        self.render_hz = render_hz
        self.panel_hz = panel_hz
        self.trail_hz = trail_hz
        self.scene = Scene(self.state, label_hz)
        self.panel = Panel(self.state, actions, demo, history)
        history = self.panel.history
        self.zones = ZoneLayer(
            history if isinstance(history, ObstacleHistory) else None, zone_period_s
        )
        self.reliability = ReliabilityPanel(
            history if isinstance(history, ForecastHistory) else None, calibration_period_s
        )
        self.render_cpu_s = 0.0  # [s] CPU time the render thread spent in its passes
        self.render_passes = 0
        self._next_panel = 0.0
        self._next_trails = 0.0
        self._server: viser.ViserServer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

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
        self.panel.build(server)
        self.zones.build(server)
        self.reliability.build(server)
        self._render_pass(force=True)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="ontime-dashboard", daemon=True)
        self._thread.start()
        log.info("viser on http://%s:%d", self.host, self.port)

    def publish(self, msg: StreamMessage) -> None:
        """Take one stream message as the hub holds it (service.messages); thread-safe, never
        blocks on rendering."""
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

    def _render_pass(self, force: bool = False) -> None:
        cpu0 = time.thread_time()
        server = self.server
        now = time.monotonic()
        panel_due = force or now >= self._next_panel
        with server.atomic():
            self.scene.draw_map(server)
            self.scene.draw_fleet(server)
            self.scene.draw_obstacles(server)
            self.scene.draw_yields(server)
            self.scene.draw_reservations(server)
            self.scene.draw_labels(server)
            self.panel.draw_obstacles()
            self.panel.send_alerts(server)
            self.panel.follow_cameras()
            if force or now >= self._next_trails:
                t0 = time.monotonic()
                self.scene.trails.draw(server)
                # At trail_hz, or slower when drawing them costs more than a fortieth of the
                # time (a thousand robots' trails): the poses come first.
                spent = time.monotonic() - t0
                self._next_trails = now + max(1.0 / self.trail_hz, TRAIL_BUDGET_INVERSE * spent)
            if panel_due:
                t0 = time.monotonic()
                self.panel.draw_table()
                self.panel.draw_charts()
                self.zones.draw(server)
                self.reliability.draw()
                # At panel_hz, or slower when a pass costs more than a fortieth of the time
                # (the schedule of a thousand robots)
                spent = time.monotonic() - t0
                self._next_panel = now + max(1.0 / self.panel_hz, PANEL_BUDGET_INVERSE * spent)
        self.render_cpu_s += time.thread_time() - cpu0
        self.render_passes += 1
